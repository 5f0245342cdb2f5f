"""Where a policy trains or runs: ``cpu``, ``cuda``, ``cuda:N`` or ``auto`` (the first GPU torch sees, else
the CPU). Resolved before any data is read, so a machine without the device refuses at once."""

from __future__ import annotations

import torch

DEVICE_HELP = "cpu, cuda, cuda:N, or auto (cuda where torch sees a GPU, else cpu)"


class DeviceError(ValueError):
    pass


def resolve_device(name: str | torch.device) -> torch.device:
    """The torch device ``name`` means here; DeviceError (one line, with what torch.cuda reports) where this
    machine has no such device."""
    if str(name) == "auto":
        return resolve_device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        raise DeviceError(f"device {str(name)!r}: choose {DEVICE_HELP}") from None
    if device.type == "cpu":
        return torch.device("cpu")
    if device.type != "cuda":
        raise DeviceError(f"device {str(name)!r}: choose {DEVICE_HELP}")
    if not torch.cuda.is_available():
        built = f"CUDA {torch.version.cuda}" if torch.version.cuda else "no CUDA support"
        raise DeviceError(f"device {str(name)!r}: no CUDA device is available (torch.cuda.is_available() is False, "
                          f"device_count() {torch.cuda.device_count()}; torch {torch.__version__} built with {built})")
    index = torch.cuda.current_device() if device.index is None else device.index
    if index >= torch.cuda.device_count():
        raise DeviceError(f"device {str(name)!r}: torch sees {torch.cuda.device_count()} CUDA device(s), "
                          f"cuda:0 to cuda:{torch.cuda.device_count() - 1}")
    return torch.device("cuda", index)  # with its index, so that metrics name the GPU that ran


def device_record(device: torch.device) -> dict[str, str]:
    """What metrics.jsonl notes of the device: its name, and the GPU's model."""
    if device.type == "cuda":
        return {"device": str(device), "device_name": torch.cuda.get_device_name(device)}
    return {"device": str(device)}
