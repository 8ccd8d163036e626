"""Tests of the cascade backends (fusion_svc/local_tracker/backends.py).

The OpenCL comparison needs an OpenCL device visible to OpenCV: in CI, Debian's
``pocl-opencl-icd`` with ``OPENCV_OPENCL_DEVICE=:CPU:``; it is skipped otherwise.
"""

import cv2
import numpy as np
import pytest

from fusion_svc.config import SENSORS, Config
from fusion_svc.errors import ConfigError
from fusion_svc.local_tracker import backends
from fusion_svc.local_tracker.backends import (
    CpuBackend,
    available_backends,
    make_backend,
    opencl_info,
)
from fusion_svc.local_tracker.detect import FaceDetector
from fusion_svc.sim.camera import SimCamera
from fusion_svc.sim.scenes import render_sequence

CFG = Config()


def test_cpu_and_auto_without_accelerators():
    assert isinstance(make_backend("cpu"), CpuBackend) and make_backend("cpu").name == "cpu"
    assert "cpu" in available_backends()
    if not backends.cuda_available() and not opencl_info().gpu:
        assert make_backend("auto").name == "cpu"


def test_unknown_backend_is_refused():
    with pytest.raises(ConfigError, match="--detector: expected one of"):
        make_backend("tpu")


@pytest.mark.skipif(hasattr(cv2, "cuda_CascadeClassifier"), reason="this OpenCV has CUDA")
def test_cuda_is_refused_with_a_clear_message():
    with pytest.raises(ConfigError, match="has no CUDA cascade.*--detector cpu"):
        make_backend("cuda")


def test_opencl_refused_without_a_device(monkeypatch):
    monkeypatch.setattr(backends, "opencl_info", lambda: backends.OpenCLInfo(False))
    with pytest.raises(ConfigError, match="no OpenCL device.*pocl-opencl-icd"):
        make_backend("opencl")


@pytest.mark.parametrize("sensor", SENSORS)
def test_opencl_finds_the_same_faces_as_cpu(sensor):
    if not opencl_info().available:
        pytest.skip(
            "no OpenCL device visible to OpenCV (install pocl-opencl-icd and set "
            "OPENCV_OPENCL_DEVICE=:CPU:)"
        )
    cam = SimCamera(sensor, CFG.tracker.sensors[sensor], CFG.sim)
    cpu = FaceDetector(CFG.tracker, CFG.tracker.sensors[sensor], backend=make_backend("cpu"))
    ocl = FaceDetector(CFG.tracker, CFG.tracker.sensors[sensor], backend=make_backend("opencl"))
    n = 0
    for f in render_sequence(cam, "hard", 12, np.random.default_rng(1)):
        a, b = cpu.detect(f.colour), ocl.detect(f.colour)
        assert b.backend == "opencl"
        assert (a.face, a.eyes, a.searched) == (b.face, b.eyes, b.searched)
        n += a.found
    assert n >= 10
