"""Bayesian single-view depth on the GPU (wgpu): MC dropout or a deep ensemble over a
ResNet18 U-Net, with epistemic and aleatoric uncertainty. numpy in, numpy out.

    import bayesdepth, numpy as np
    with bayesdepth.Predictor() as p:            # the built-in demo model
        r = p.predict(image_u8_hxwx3, passes=16, seed=0)
        r.depth                                  # float32 (H, W), metres
        r.epistemic, r.aleatoric, r.total        # float32 (H, W) variances, m^2

The same runtime as the `bayesdepth` CLI: for the same image, model, passes and seed the
arrays equal the CLI's npy files bit for bit. `bayesdepth.ray` spreads a dataset folder over
a Ray cluster with the CLI's metrics and files.
"""

from ._native import (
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
