"""Bayesian single-view depth on the GPU (wgpu): MC dropout or a deep ensemble over a
ResNet18 U-Net, with epistemic and aleatoric uncertainty. numpy in, numpy out.

    import bayesdepth, numpy as np
    with bayesdepth.Predictor() as p:            # the built-in demo model
        r = p.predict(image_u8_hxwx3, passes=16, seed=0)
        r.depth                                  # float32 (H, W), metres
        r.epistemic, r.aleatoric, r.total        # float32 (H, W) variances, m^2

The same runtime as the `bayesdepth` CLI: for the same image, model, passes and seed the
arrays equal the CLI's npy files bit for bit. Like the CLI, importing it on an AMD Zen 5 or
later with AVX-512 whose lavapipe is Mesa 22's sets LP_NATIVE_VECTOR_WIDTH=512 unless it is set. `bayesdepth.ray` spreads a dataset folder over
a Ray cluster with the CLI's metrics and files.
"""

import os as _os

from . import _native

# As the CLI does: on an AMD Zen 5 or later with AVX-512 whose lavapipe is Mesa 22's, ask it
# for 512-bit vectors (measured faster there) unless LP_NATIVE_VECTOR_WIDTH is set; before any
# Predictor opens an instance, since the driver reads the variable then.
if _native._lavapipe_should_widen():
    _os.environ[_native._LAVAPIPE_WIDTH_ENV] = _native._LAVAPIPE_WIDE_BITS

from ._native import (  # noqa: E402
    BayesDepthError,
    Dataset,
    DeviceError,
    EvalAccumulator,
    Model,
    ModelError,
    Prediction,
    Predictor,
    __version__,
    adapters,
)

__all__ = [
    "BayesDepthError",
    "Dataset",
    "DeviceError",
    "EvalAccumulator",
    "Model",
    "ModelError",
    "Prediction",
    "Predictor",
    "__version__",
    "adapters",
]
