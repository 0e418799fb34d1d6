"""The calibration review panel: supervisors judge each camera's radiometric calibration."""
