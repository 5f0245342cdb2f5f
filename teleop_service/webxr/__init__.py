"""The WebXR headset: an HTTPS + websocket server (server.py), its page (static/), the message and
button mapping (protocol.py) and a self-signed certificate (certs.py). The Device is
teleop_service.devices.webxr.WebXRDevice."""
