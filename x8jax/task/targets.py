"""The paper's 75 evaluation targets (phi_ref, theta_ref) in degrees, 25 per reference set.

Episode k of a set flies target k. "Nominal" in the paper's tables is the mean of easy and medium.
"""

import numpy as np

REFERENCE_SETS = ("easy", "medium", "hard")
WIND_REFERENCE_SETS = REFERENCE_SETS[:2]  # the paper flies its wind settings on easy and medium

_TARGETS_DEG = {
    # phi ~ U(-30, 30), theta ~ U(-20, 20)
    "easy": [
        (-13.52, -11.71), (-1.43, 13.25), (-1.20, -3.18), (6.49, 5.47), (-12.12, 0.94),
        (-27.25, 4.83), (5.09, -3.99), (28.39, 4.08), (2.07, -5.76), (11.27, 0.47),
        (29.18, 1.46), (-21.14, -14.68), (-6.17, -15.81), (-16.01, -6.28), (3.46, 3.46),
        (-0.11, -6.79), (-24.73, 12.23), (23.80, 3.04), (13.11, 1.40), (14.17, 1.19),
        (5.63, -5.23), (-21.67, -19.89), (14.76, -3.66), (-27.11, 11.26), (8.03, 16.31),
    ],
    # |phi| in 30-45, |theta| in 20-25
    "medium": [
        (31.83, 21.22), (40.38, -20.92), (-33.23, -21.80), (36.68, 24.54), (34.54, 21.02),
        (-39.79, 23.95), (34.53, 24.10), (41.64, 20.89), (31.59, -24.36), (-42.65, 23.11),
        (31.14, -23.82), (-34.69, -20.78), (-33.94, -24.09), (-37.89, -23.22), (-36.53, 23.11),
        (-30.99, 24.96), (-44.17, -20.79), (31.24, -24.97), (-37.85, 20.81), (34.39, -21.16),
        (38.19, 22.26), (43.25, -22.63), (31.01, 20.05), (32.58, 21.25), (40.26, 22.06),
    ],
    # |phi| in 45-60, |theta| in 25-30
    "hard": [
        (55.97, 29.89), (-58.67, 26.04), (46.45, 26.91), (-51.79, 27.75), (47.37, 26.16),
        (-54.88, -27.31), (-53.83, -25.63), (54.79, -29.84), (-55.18, -29.54), (-46.98, -29.58),
        (52.03, 26.40), (59.54, -25.66), (47.39, 29.55), (52.81, 27.08), (-46.51, 26.96),
        (54.52, -27.56), (59.73, -26.52), (52.64, -26.39), (45.48, -26.45), (-52.41, -25.34),
        (56.97, -26.58), (-48.09, 29.47), (54.31, 25.37), (-47.62, -29.07), (53.22, -26.43),
    ],
}


def targets_deg(refs: str) -> np.ndarray:
    """(25, 2) targets of a reference set, degrees."""
    if refs not in _TARGETS_DEG:
        raise ValueError(f"unknown reference set {refs!r}; choose one of {REFERENCE_SETS}")
    return np.array(_TARGETS_DEG[refs], dtype=np.float64)


def targets_rad(refs: str) -> np.ndarray:
    """(25, 2) targets of a reference set, radians."""
    return np.deg2rad(targets_deg(refs))
