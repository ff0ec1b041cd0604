"""On-board runtime for the Raspberry Pi Zero W: radar and actuators close the loop."""
