# The firmware's version, reported in the info message; the host checks it after flashing.
VERSION = (0, 1, 0)
