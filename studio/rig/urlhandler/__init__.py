"""pyserial URL handlers of the studio (``serial.protocol_handler_packages``): ``sim://``."""
