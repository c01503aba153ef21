"""Argument types shared by every command of the ``spacetrees`` command line."""

from __future__ import annotations

import argparse


def size_arg(text):
    """An image size ``WxH`` (``argparse`` type): ``"512x384"`` -> ``(512, 384)``."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 512x384, got {text!r}") from None
    if w < 1 or h < 1:
        raise argparse.ArgumentTypeError("size must be positive")
    return w, h


def scene_arg(text):
    """A mesh path or the name of a built-in scene, loaded as a :class:`~spacetrees.Scene`."""
    from .demo import demo_scene, demo_scenes
    from .scene import load

    if text in demo_scenes():
        return demo_scene(text)
    return load(text)
