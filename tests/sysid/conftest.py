"""Shared synthetic systems for the sysid tests (fixed seeds)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

#: a known stable second-order system:
#: A = 1 − 1.5 q⁻¹ + 0.7 q⁻², B = q⁻¹ + 0.5 q⁻², C = 1 − 0.5 q⁻¹ + 0.2 q⁻²
A_TRUE = np.array([1.0, -1.5, 0.7])
B_TRUE = np.array([0.0, 1.0, 0.5])
C_TRUE = np.array([1.0, -0.5, 0.2])


@pytest.fixture
def white_input() -> np.ndarray:
    return np.random.Generator(np.random.PCG64(1)).standard_normal(4000)


@pytest.fixture
def noise_free(white_input: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return white_input, lfilter(B_TRUE, A_TRUE, white_input)


@pytest.fixture
def armax_data(white_input: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e = 0.3 * np.random.Generator(np.random.PCG64(2)).standard_normal(white_input.size)
    return white_input, lfilter(B_TRUE, A_TRUE, white_input) + lfilter(C_TRUE, A_TRUE, e)


@pytest.fixture
def arx_data(white_input: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e = 0.3 * np.random.Generator(np.random.PCG64(3)).standard_normal(white_input.size)
    return white_input, lfilter(B_TRUE, A_TRUE, white_input) + lfilter([1.0], A_TRUE, e)
