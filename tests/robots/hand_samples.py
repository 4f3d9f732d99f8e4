"""Sample hand keypoints for the robots tests (a module, not conftest: test modules import it)."""

import numpy as np


def right_hand_keypoints() -> np.ndarray:
    """(21, 3) a flat right hand, palm down (palm faces -z), fingers along +y, thumb towards -x."""
    kp = np.zeros((21, 3))
    kp[1:5] = [[-0.025, 0.025, 0], [-0.045, 0.045, 0], [-0.06, 0.065, 0], [-0.07, 0.085, 0]]
    for base, x, length in ((5, -0.025, 0.08), (9, -0.005, 0.085), (13, 0.015, 0.08), (17, 0.033, 0.065)):
        y0 = 0.09 if base != 17 else 0.08
        for k in range(4):
            kp[base + k] = [x - 0.001 * k, y0 + length * k / 3, -0.004 * k]
    return kp
