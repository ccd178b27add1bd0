"""The extension module behind the package `bayesdepth` (which re-exports all of it): the
predictor, the CLI's dataset folders, metrics and output files. The GIL is released while
files load and while the GPU works.
"""

import os
from typing import Any, Sequence, Union

import numpy as np
import numpy.typing as npt

__version__: str

ModelArg = Union[str, os.PathLike[str], bytes]
ImageArg = Union[npt.NDArray[np.uint8], str, os.PathLike[str]]

class BayesDepthError(Exception):
    """An error of the bayesdepth runtime (the base of ModelError and DeviceError)."""

class ModelError(BayesDepthError):
    """A weight file that is malformed or does not fit the architecture."""

class DeviceError(BayesDepthError):
    """No adapter, out of GPU memory, a device limit, or another device failure."""

class Prediction:
    """Depth and uncertainty of one image (all float32 arrays of the image's (H, W))."""

    depth: npt.NDArray[np.float32]
    """Mean depth over the samples, metres."""
    epistemic: npt.NDArray[np.float32]
    """Population variance of the samples' depths (model uncertainty), m^2."""
    aleatoric: npt.NDArray[np.float32]
    """Mean of the samples' predicted variance c b^2 (data uncertainty), m^2."""
    total: npt.NDArray[np.float32]
    """epistemic + aleatoric, m^2 (np.sqrt gives the total standard deviation)."""
    samples: int
    """Samples averaged: passes (MC dropout) or members x passes (an ensemble)."""
    timings: dict[str, float]
    """Wall-clock `seconds` of the call and `seconds_per_sample`."""

    def save(self, out: Union[str, os.PathLike[str]], stem: str) -> list[str]:
        """Writes the files `bayesdepth predict --out OUT` writes for an image of this stem:
        OUT/STEM_depth.png (16-bit mm), _depth.npy, _epistemic.npy, _aleatoric.npy,
        _total.npy (float32), _depth_color.png and _uncertainty_color.png, the same bytes,
        all of them or none (OUT is created where missing). Returns the paths written."""

class Predictor:
    """MC dropout over one model, or a deep ensemble over several, on a GPU device of its
    own. A context manager: leaving the `with` block frees the GPU memory (as close() does).
    """

    def __init__(
        self,
        models: Union[ModelArg, Sequence[ModelArg], None] = None,
        *,
        dropout_p: float | None = None,
        dropout_sites: Union[str, Sequence[int], None] = None,
        aleatoric_c: float = 2.0,
        adapter: str | None = None,
        batch: int | None = None,
        weights: str = "as-stored",
        resident: int | None = None,
    ) -> None:
        """Loads the weights and builds every GPU pipeline.

        models: a safetensors path or its bytes (MC dropout; a file with several members is
            an ensemble), a list of them (a deep ensemble), or None for the built-in demo
            model (models/demo_cenc.safetensors).
        dropout_p: replaces the file's dropout probability.
        dropout_sites: replaces the file's dropout sites: a variant name ("CEnc", "CDec",
            ...), "none", or a list of site ids (docs/specification.md section 3).
        aleatoric_c: c in the aleatoric variance c b^2 (2: the Laplace variance).
        adapter: the first adapter whose name contains this (e.g. "llvmpipe") or whose PCI
            bus id it is (see adapters()); None: the best there is (a discrete GPU first), or
            WGPU_ADAPTER_NAME where it is set.
        batch: MC samples per dispatch (None: chosen from the device).
        weights: how the conv weights are stored on the device: "as-stored" (f16 where the
            file's values are f16, as f16 textures or f16 pairs in storage buffers: half the
            memory, the same bits), "f32", or "f16" (every weight rounded to f16 on load; for
            f32 files, at a small measured error).
        resident: an ensemble's members whose weights stay on the device (None: all); with
            fewer, each member is written into one of that many slots per image from host
            memory: GPU memory stops growing with the members, the results are the same bits.

        Raises ModelError for a bad weight file, OSError for an unreadable one, DeviceError
        when there is no adapter, ValueError and TypeError for bad arguments.
        """

    def predict(
        self,
        image: ImageArg,
        *,
        passes: int = 16,
        seed: int = 0,
        budget_ms: float | None = None,
        until_converged: float | None = None,
    ) -> Prediction:
        """Depth and uncertainty of `image`: a uint8 array of shape (H, W, 3), RGB, or a path
        to a PNG or JPEG (decoded as the CLI decodes it, EXIF orientation applied).

        passes: MC dropout passes M (an ensemble: passes per member, usually 1).
        seed: seed of the dropout masks (the same seed gives the same result).
        budget_ms: anytime MC dropout: as many of the passes as fit in this many
            milliseconds, in whole batches (at least one); `samples` says how many ran, and
            the result is that of `passes=samples`.
        until_converged: anytime MC dropout: stop, in whole batches, once the mean relative
            change of the per-pixel standard deviation over the latest batch is below this.

        Raises TypeError for an array that is not uint8, ValueError for a wrong shape or
        zero passes, DeviceError for a size the device cannot hold.
        """

    def info(self) -> dict[str, Any]:
        """The adapter (name, backend, device type, driver), its profile (limits,
        subgroups), the conv kernels' geometry, the models, their `name` in eval tables
        (the file stem, or "ensemble(N)"), dropout, members, resident_members and batch."""

    def memory(self) -> dict[str, int]:
        """GPU bytes held: weights, activations, accumulators, staging, uniforms, total."""

    def close(self) -> None:
        """Frees the GPU resources; the predictor refuses work afterwards."""

    def __enter__(self) -> "Predictor": ...
    def __exit__(self, *exc: object) -> bool: ...

class Model:
    @staticmethod
    def inspect(model: ModelArg | None = None) -> dict[str, Any]:
        """What a weight file holds (a path or bytes; None: the built-in demo model):
        members, widths, input size, normalization, heads, dropout, parameter count."""

class Dataset:
    """A dataset folder (intrinsics.json, rgb/*.png|jpg, depth/*.png in 16-bit millimetres),
    read as `bayesdepth eval --data` reads it."""

    def __init__(self, root: Union[str, os.PathLike[str]]) -> None:
        """Opens the folder; OSError or ValueError name what is missing or malformed."""
    root: str
    frames: list[str]
    """File names in rgb/, sorted: the order the CLI evaluates them in."""
    def __len__(self) -> int: ...
    def rgb(self, i: int) -> npt.NDArray[np.uint8]:
        """Frame i's image, uint8 (H, W, 3), decoded as the CLI decodes it."""
    def depth(self, i: int) -> npt.NDArray[np.float32]:
        """Frame i's ground truth, float32 (H, W) metres (0: no measurement)."""

class EvalAccumulator:
    """The metrics of a set of images for one model and one M, as `bayesdepth eval`
    computes them: depth metrics averaged over images, AUCE and AUSE pooled over every valid
    pixel. Parts accumulated apart merge into the metrics of the whole (sums, counts and
    kept pixels add up); to_bytes() and pickling carry one between processes."""

    def __init__(self, min_depth: float = 1e-3, max_depth: float = 10.0, *, capacity: int = 1 << 24) -> None:
        """Valid ground truth lies strictly between min_depth and max_depth (metres); AUSE
        is exact up to `capacity` pixels (past it, from a uniform sample of them)."""
    def add(self, gt: npt.NDArray[np.float32], depth: npt.NDArray[np.float32], total: npt.NDArray[np.float32]) -> None:
        """Adds an image: ground truth, predicted depth and total variance, float32 (H, W)."""
    def merge(self, other: "EvalAccumulator") -> None:
        """Folds in another part of the set (same range and capacity)."""
    images: int
    def finish(self) -> dict[str, Any] | None:
        """`images`, `depth` and `uncertainty` as a row of `bayesdepth eval --json` has them;
        None while no image had a valid pixel."""
    def to_bytes(self) -> bytes: ...
    @staticmethod
    def from_bytes(data: bytes) -> "EvalAccumulator":
        """The accumulator to_bytes() wrote; ValueError for other bytes."""

def _lavapipe_should_widen() -> bool:
    """Whether to set LP_NATIVE_VECTOR_WIDTH=512 before any Predictor (the CLI's rule)."""

def adapters() -> list[dict[str, str]]:
    """The adapters wgpu enumerates: name, backend, device_type ("DiscreteGpu", "Cpu", ...),
    driver and pci_bus_id ("" where the driver does not say)."""
