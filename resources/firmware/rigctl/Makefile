# Build the rig controller firmware with Debian's arduino-mk (apt-get install arduino-mk
# arduino-core-avr gcc-avr avr-libc):
#   make                      -> build-uno/rigctl.elf and .hex
#   make OBJDIR=/some/dir     -> build elsewhere (the tests and `studio rig emulate` do this)
#   make upload               -> flash a board on MONITOR_PORT (default /dev/ttyACM0)
# Build outputs are never committed (see .gitignore).
BOARD_TAG = uno
TARGET = rigctl
MONITOR_PORT ?= /dev/ttyACM0
MONITOR_BAUDRATE = 115200
OBJDIR ?= build-$(BOARD_TAG)
# gcc-avr 5.4 with core 1.8.7: WString.cpp needs DECIMAL_DIG (Debian packaging quirk).
CPPFLAGS += -DDECIMAL_DIG=__DECIMAL_DIG__
# Bigger serial buffers: a long reply (HELLO, STATUS) never blocks the main loop.
CPPFLAGS += -DSERIAL_TX_BUFFER_SIZE=256 -DSERIAL_RX_BUFFER_SIZE=128
include /usr/share/arduino/Arduino.mk
