"""Targets defined outside `ktrl`: pure maps of one state, named in params by import path.

    target.transform: targets.example:dim_right_half     (frames, for env.game: pong)
    target.transform: targets.example:cartpole_degrees   (vector states, for CartPole-v1)

DVC runs every stage in the repository root, where `targets` is importable; this file is a
dependency of every stage that plays or reads the target task (dvc.yaml), so a change here reruns
them. A transform composes with the built-in ones: `rot90+targets.example:dim_right_half`.
"""

import numpy as np


def dim_right_half(stack: np.ndarray) -> np.ndarray:
    """(4, 84, 84) uint8 -> the same stack with the right half of every frame at half its grey level:
    Pong's right paddle and the ball over there, fainter."""
    out = stack.copy()
    out[..., 42:] //= 2
    return out


def cartpole_degrees(state: np.ndarray) -> np.ndarray:
    """(4,) float32 CartPole state -> the same state with the pole's angle and angular velocity
    in degrees instead of radians: a change of units, linear, that a linear G_T can undo."""
    return state * np.array([1.0, 1.0, 180.0 / np.pi, 180.0 / np.pi], np.float32)
