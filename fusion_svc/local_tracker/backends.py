"""Where the Haar cascades run: ``cpu``, ``opencl`` (OpenCV's T-API on ``cv2.UMat``), ``cuda``.

:func:`make_backend` turns a name (``--detector``, ``TrackerConfig.detector``) into a
:class:`CascadeBackend`; the detector's ROI logic is the same for all of them.

- ``cpu``: ``cv2.CascadeClassifier`` on numpy images.
- ``opencl``: the same classifier on ``cv2.UMat`` images, so OpenCV may run its OpenCL Haar
  kernels. Results are the same faces as ``cpu``. Note: OpenCV only builds those kernels for
  devices whose vendor it recognises (AMD, Intel, NVIDIA); on other devices (e.g. PoCL, the
  CPU OpenCL of CI) the T-API silently runs the cascade on the CPU.
  :func:`opencl_info` says which case applies; the benchmark reports it.
- ``cuda``: ``cv2.cuda_CascadeClassifier`` on ``cv2.cuda_GpuMat``, only when the installed
  OpenCV was built with CUDA and its contrib modules and a CUDA device is present; otherwise
  refused with a :class:`~fusion_svc.errors.ConfigError` saying so (the pip wheels
  ``opencv-python[-headless]`` have no CUDA).
- ``auto``: ``cuda`` if usable, else ``opencl`` if the default OpenCL device is a GPU whose
  Haar kernels OpenCV builds, else ``cpu``. The chosen name is in every ``track`` frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import ConfigError

__all__ = [
    "BACKENDS",
    "Box",
    "CascadeBackend",
    "CpuBackend",
    "OpenCLBackend",
    "CudaBackend",
    "OpenCLInfo",
    "opencl_info",
    "cuda_available",
    "make_backend",
    "available_backends",
]

BACKENDS = ("auto", "cpu", "opencl", "cuda")
#: (x, y, w, h), px
Box = tuple[int, int, int, int]


class CascadeBackend:
    """Runs a cascade on a grey image; subclasses choose where (CPU, OpenCL, CUDA)."""

    name = "cpu"

    def upload(self, grey: np.ndarray):
        """The image in the backend's own container (identity on the CPU)."""
        return grey

    def detect(
        self,
        cascade: cv2.CascadeClassifier,
        img,
        *,
        scale_factor: float,
        min_neighbors: int,
        min_size: int,
        max_size: int = 0,
    ) -> list[Box]:
        """``detectMultiScale`` with square min/max sizes (``max_size`` 0: no limit)."""
        found = cascade.detectMultiScale(
            img,
            scaleFactor=scale_factor,
            minNeighbors=min_neighbors,
            minSize=(min_size, min_size),
            maxSize=(max_size, max_size),
        )
        return [tuple(int(v) for v in r) for r in found]  # type: ignore[misc]


class CpuBackend(CascadeBackend):
    """Plain ``cv2.CascadeClassifier`` on numpy images."""


@dataclass(frozen=True, slots=True)
class OpenCLInfo:
    """available : an OpenCL device is usable; device : its name; gpu : it is a GPU;
    haar_kernels : OpenCV builds its OpenCL Haar kernels for this vendor (else the T-API runs
    the cascade on the CPU)."""

    available: bool
    device: str = ""
    gpu: bool = False
    haar_kernels: bool = False


def opencl_info() -> OpenCLInfo:
    """What OpenCV's OpenCL (T-API) can do here (honours ``OPENCV_OPENCL_DEVICE``)."""
    if not cv2.ocl.haveOpenCL():
        return OpenCLInfo(False)
    cv2.ocl.setUseOpenCL(True)
    if not cv2.ocl.useOpenCL():
        return OpenCLInfo(False)
    d = cv2.ocl.Device.getDefault()
    if not d.available():
        return OpenCLInfo(False)
    return OpenCLInfo(
        True,
        d.name(),
        bool(d.type() & cv2.ocl.Device_TYPE_GPU),
        bool(d.isAMD() or d.isIntel() or d.isNVidia()),
    )


class OpenCLBackend(CascadeBackend):
    """The cascade on ``cv2.UMat`` (OpenCV's transparent API)."""

    name = "opencl"

    def __init__(self) -> None:
        info = opencl_info()
        if not info.available:
            raise ConfigError(
                "--detector opencl: no OpenCL device is available to OpenCV "
                "(install an OpenCL ICD, e.g. Debian pocl-opencl-icd, and set "
                "OPENCV_OPENCL_DEVICE=:CPU: for the CPU device; or use "
                "--detector cpu)"
            )
        self.info = info

    def upload(self, grey: np.ndarray):
        return cv2.UMat(grey)


def cuda_available() -> bool:
    """True if this OpenCV has the CUDA cascade and sees a CUDA device."""
    if not hasattr(cv2, "cuda_CascadeClassifier"):
        return False
    try:
        return cv2.cuda.getCudaEnabledDeviceCount() > 0
    except cv2.error:
        return False


class CudaBackend(CascadeBackend):
    """OpenCV's CUDA cascade (``cv2.cuda_CascadeClassifier``) on ``cv2.cuda_GpuMat``.

    Cascades are re-created on the GPU from the file of each CPU cascade (OpenCV's CUDA
    cascade reads the same Haar XML files).
    """

    name = "cuda"

    def __init__(self) -> None:
        if not hasattr(cv2, "cuda_CascadeClassifier"):
            raise ConfigError(
                f"--detector cuda: this OpenCV ({cv2.__version__}) has no CUDA cascade "
                "(cv2.cuda_CascadeClassifier); the opencv-python wheels are built without "
                "CUDA. Build OpenCV with CUDA and opencv_contrib, or use --detector "
                "cpu|opencl"
            )
        if not cuda_available():
            raise ConfigError(
                "--detector cuda: OpenCV has the CUDA cascade but sees no CUDA "
                "device (cv2.cuda.getCudaEnabledDeviceCount() == 0)"
            )
        self._gpu: dict[int, object] = {}
        self._paths: dict[int, str] = {}

    def register(self, cascade: cv2.CascadeClassifier, path: str) -> None:
        """Tell the backend which file a CPU cascade came from (the detector does this)."""
        self._paths[id(cascade)] = path

    def upload(self, grey: np.ndarray):
        g = cv2.cuda_GpuMat()
        g.upload(grey)
        return g

    def detect(
        self,
        cascade: cv2.CascadeClassifier,
        img,
        *,
        scale_factor: float,
        min_neighbors: int,
        min_size: int,
        max_size: int = 0,
    ) -> list[Box]:
        gc = self._gpu.get(id(cascade))
        if gc is None:
            gc = cv2.cuda_CascadeClassifier.create(self._paths[id(cascade)])
            self._gpu[id(cascade)] = gc
        gc.setScaleFactor(scale_factor)
        gc.setMinNeighbors(min_neighbors)
        gc.setMinObjectSize((min_size, min_size))
        gc.setMaxObjectSize((max_size, max_size) if max_size else (0, 0))
        found = gc.convert(gc.detectMultiScale(img))
        return [tuple(int(v) for v in r) for r in (found if found is not None else [])]


def make_backend(name: str) -> CascadeBackend:
    """The backend called ``name`` (one of :data:`BACKENDS`); ``auto`` picks as described in
    the module docstring. Raises :class:`ConfigError` for an unknown or unusable backend."""
    if name == "cpu":
        return CpuBackend()
    if name == "opencl":
        return OpenCLBackend()
    if name == "cuda":
        return CudaBackend()
    if name == "auto":
        if cuda_available():
            return CudaBackend()
        info = opencl_info()
        if info.available and info.gpu and info.haar_kernels:
            return OpenCLBackend()
        cv2.ocl.setUseOpenCL(False)
        return CpuBackend()
    raise ConfigError(f"--detector: expected one of {BACKENDS}, found {name!r}")


def available_backends() -> tuple[str, ...]:
    """The concrete backends that can run here (``cpu`` always)."""
    out = ["cpu"]
    if opencl_info().available:
        out.append("opencl")
    if cuda_available():
        out.append("cuda")
    return tuple(out)
