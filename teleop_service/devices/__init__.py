"""Input devices. Each maps its own buttons and axes onto the interface's primitives (DeviceState)."""
