"""Bayesian single-view depth on the GPU (wgpu): MC dropout or a deep ensemble over a
ResNet18 U-Net, with epistemic and aleatoric uncertainty. numpy in, numpy out.

    import bayesdepth, numpy as np
    with bayesdepth.Predictor() as p:            # the built-in demo model
        r = p.predict(image_u8_hxwx3, passes=16, seed=0)
        r.depth                                  # float32 (H, W), metres
        r.epistemic, r.aleatoric, r.total        # float32 (H, W) variances, m^2

The same runtime as the `bayesdepth` CLI: for the same image, model, passes and seed the
arrays equal the CLI's npy files bit for bit. Like the CLI, importing it where lavapipe is
Mesa 22's sets LP_NATIVE_VECTOR_WIDTH=512 on an AMD Zen 5 or later with AVX-512 and
LP_NUM_THREADS to 2 a CPU on at most 2 CPUs, each unless it is set. `bayesdepth.ray` spreads a dataset folder over
a Ray cluster with the CLI's metrics and files.
"""

import os as _os

from . import _native

# As the CLI does: where lavapipe is Mesa 22's, ask it for 512-bit vectors on an AMD Zen 5 or
# later with AVX-512 and for 2 worker threads a CPU on at most 2 CPUs (each measured faster
# there), each unless the user set it; before any Predictor opens an instance, since the
# driver reads the variables then.
for _name, _value in _native._lavapipe_env():
    _os.environ[_name] = _value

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
