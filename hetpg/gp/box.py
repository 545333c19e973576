"""The hyperparameter box and the default starts (natural logarithms, standardised units).

The box keeps the evidence maximisation well posed: length scales from 1e-3 to 1e5 data std
(as scikit-learn: an irrelevant input can switch itself off), signal std within [1e-3, 1e2], a
strictly positive noise.
"""

import numpy as np

LOG_LENGTH_BOUNDS = (np.log(1e-3), np.log(1e5))
LOG_SIGNAL_BOUNDS = (np.log(1e-3), np.log(1e2))
LOG_NOISE_BOUNDS = (np.log(1e-4), np.log(1e1))
LOG_H_NOISE_BOUNDS = (np.log(1e-2), np.log(1e1))
"""A learned h-process noise std >= 1e-2 (standardised z units): "small noise for stability",
Sec. 2.2."""

_DEFAULT_START = {"log_length": 0.0, "log_signal": 0.0, "log_noise": 0.5 * np.log(0.1)}
_DEFAULT_H_LOG_NOISE = np.log(0.5)


def bounds(d, learn_noise, noise_bounds=LOG_NOISE_BOUNDS):
    """The box of theta for d inputs: [log l (d), log sigma_f] (+ [log sigma_n])."""
    box = [LOG_LENGTH_BOUNDS] * d + [LOG_SIGNAL_BOUNDS]
    return box + [noise_bounds] if learn_noise else box


def default_start(d, learn_noise):
    """The starting theta of a cold fit: unit length scales and signal, noise variance 0.1."""
    start = np.r_[np.full(d, _DEFAULT_START["log_length"]), _DEFAULT_START["log_signal"]]
    return np.r_[start, _DEFAULT_START["log_noise"]] if learn_noise else start


def default_h_start(d):
    """The starting theta_h (d + 2,) of the h-process before a GP's length scales replace its
    first d entries: unit length scales and signal, noise std 0.5."""
    return np.r_[np.zeros(d), 0.0, _DEFAULT_H_LOG_NOISE]
