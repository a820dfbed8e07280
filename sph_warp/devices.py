"""Which Warp device a call runs on when the caller does not say: the GPU when Warp sees one, else the CPU."""

import warp as wp

__all__ = ["default_device", "resolve_device"]


def default_device():
    """'cuda:0' when Warp sees a GPU, else 'cpu'."""
    wp.init()
    return "cuda:0" if wp.is_cuda_available() else "cpu"


def resolve_device(device=None):
    """`device` itself, or default_device() for None."""
    return default_device() if device is None else device
