"""Teleoperation: devices (WebXR headset, gamepad, keyboard, the scripted operator) turned into
TeleopCommand at 20 Hz, with the semantics of the modular interface (DESIGN §5)."""
