"""The host side of a drive: its frames (link), one axis's tuner loop (axis), several axes on
one bus (axes), starting a drive process and opening the host's bus (drive_process), the DC
step test (step_test) and the process's real-time settings (rtsched). Never imports firmware_sim."""
