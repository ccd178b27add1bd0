"""Datasets bigger than one machine: `bayesdepth eval` and `bayesdepth predict` over a dataset
folder, spread over a Ray cluster with Ray Data.

    import ray, bayesdepth.ray
    ray.init()                                   # or ray.init(address="auto") on a cluster
    doc = bayesdepth.ray.evaluate("data/nyu_test", "models/cenc.safetensors",
                                  passes=16, out="out/nyu_test", num_gpus=1)

or from a shell, `python -m bayesdepth.ray --data DIR --model FILE --passes 16 --out OUT
--json metrics.json` (`--address auto` joins a cluster started with `ray start`).

What it does: the frames' indices become a Ray dataset; `map_batches` runs them through a
pool of actors, each holding one `bayesdepth.Predictor` (its GPU is the one Ray assigned to
it: `num_gpus` per worker). A worker predicts each frame of its batch, writes its files where
`out` is given (the bytes `bayesdepth predict --out` writes), and folds the frame into an
`EvalAccumulator` per M. The batch returns those accumulators' states; the driver merges
them. The merge adds sums, counts and the kept (sigma, error) pixels, so the metrics are
those of one process that saw every frame, as `bayesdepth eval --json` computes them: never
an average of averages. Each worker reads the dataset folder itself, so on several machines
the folder (and `out`) must be on a file system that every node mounts at the same path.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any, Optional, Sequence, Union

import numpy as np

import bayesdepth

ModelArg = Union[str, "os.PathLike[str]"]


def gpu_adapter(gpu_ids: Sequence[Union[int, str]], adapters: Sequence[dict[str, Any]]) -> Optional[str]:
    """What `Predictor(adapter=...)` should be given for the GPUs Ray assigned to a worker.

    `gpu_ids` is `ray.get_gpu_ids()` (indices of the node's GPUs in CUDA's order), `adapters`
    is `bayesdepth.adapters()`. No GPU assigned: None (the predictor takes the best adapter,
    lavapipe on a machine without a GPU). Otherwise the first id's GPU: the node's GPUs
    (discrete ones, else integrated ones), in PCI bus order, which is CUDA's order on a node of
    identical GPUs and always with CUDA_DEVICE_ORDER=PCI_BUS_ID; returned as its PCI bus id,
    which tells identical GPUs apart.
    """
    if not gpu_ids:
        return None
    gpus = [a for a in adapters if a["device_type"] == "DiscreteGpu"]
    if not gpus:
        gpus = [a for a in adapters if a["device_type"] == "IntegratedGpu"]
    # One adapter per GPU: Vulkan, DX12 and GL may each offer the same GPU.
    by_bus: dict[str, dict[str, Any]] = {}
    for a in gpus:
        by_bus.setdefault(a["pci_bus_id"].lower(), a)
    index = int(gpu_ids[0])
    if "" in by_bus:
        names = sorted({a["name"] for a in gpus})
        if len(names) == 1 and index == 0:
            return names[0]
        raise bayesdepth.DeviceError(
            f"Ray assigned GPU {index}, but the adapters {names} do not say their PCI bus ids, "
            "so it cannot be told which one that is"
        )
    ordered = [by_bus[bus] for bus in sorted(by_bus)]
    if index >= len(ordered):
        raise bayesdepth.DeviceError(
            f"Ray assigned GPU {index}, but wgpu finds {len(ordered)} GPU(s): "
            f"{[a['name'] for a in ordered]}"
        )
    return ordered[index]["pci_bus_id"]


def _output_dir(out: str, passes: Sequence[int], m: int) -> str:
    """Where the files of M = m go: `out` for one M, `out/passes_M` for several."""
    return out if len(passes) == 1 else os.path.join(out, f"passes_{m}")


class _Worker:
    """One Ray actor: a predictor on its GPU and the dataset folder."""

    def __init__(
        self,
        data: str,
        models: Any,
        passes: list[int],
        seed: int,
        depth_range: tuple[float, float],
        out: Optional[str],
        predictor: dict[str, Any],
    ) -> None:
        import ray

        self.dataset = bayesdepth.Dataset(data)
        self.passes, self.seed, self.range, self.out = passes, seed, depth_range, out
        options = dict(predictor)
        if options.get("adapter") is None:
            options["adapter"] = gpu_adapter(ray.get_gpu_ids(), bayesdepth.adapters())
        self.predictor = bayesdepth.Predictor(models, **options)
        self.name = self.predictor.info()["name"]

    def __call__(self, batch: dict[str, np.ndarray]) -> dict[str, list[Any]]:
        accs = {m: bayesdepth.EvalAccumulator(*self.range) for m in self.passes}
        samples = {m: 0 for m in self.passes}
        for i in batch["index"]:
            i = int(i)
            frame = self.dataset.frames[i]
            rgb, gt = self.dataset.rgb(i), self.dataset.depth(i)
            if gt.shape != rgb.shape[:2]:
                raise ValueError(
                    f"frame `{frame}`: depth is {gt.shape[1]}x{gt.shape[0]} but the image is "
                    f"{rgb.shape[1]}x{rgb.shape[0]}"
                )
            for m in self.passes:
                p = self.predictor.predict(rgb, passes=m, seed=self.seed)
                samples[m] = p.samples
                accs[m].add(gt, p.depth, p.total)
                if self.out is not None:
                    p.save(_output_dir(self.out, self.passes, m), Path(frame).stem)
        return {
            "name": [self.name] * len(self.passes),
            "passes": list(self.passes),
            "samples": [samples[m] for m in self.passes],
            "state": [accs[m].to_bytes() for m in self.passes],
        }


def _models_arg(models: Union[ModelArg, Sequence[ModelArg], None]) -> Any:
    """Models as the workers receive them: paths as strings (bytes would travel to every
    worker; give paths on a shared file system)."""
    if models is None:
        return None
    if isinstance(models, (str, os.PathLike)):
        return os.fspath(models)
    if isinstance(models, (bytes, bytearray)):
        raise TypeError("bayesdepth.ray: give the model as a path that every node can read, not bytes")
    return [os.fspath(m) for m in models]


def evaluate(
    data: Union[str, "os.PathLike[str]"],
    models: Union[ModelArg, Sequence[ModelArg], None] = None,
    *,
    passes: Union[int, Sequence[int]] = 16,
    seed: int = 0,
    min_depth: float = 1e-3,
    max_depth: Optional[float] = None,
    out: Union[str, "os.PathLike[str]", None] = None,
    name: Optional[str] = None,
    limit: Optional[int] = None,
    workers: int = 2,
    num_gpus: float = 0,
    num_cpus: float = 1,
    batch_size: int = 4,
    dropout_p: Optional[float] = None,
    dropout_sites: Union[str, Sequence[int], None] = None,
    aleatoric_c: float = 2.0,
    batch: Optional[int] = None,
    weights: str = "as-stored",
    adapter: Optional[str] = None,
) -> dict[str, Any]:
    """`bayesdepth eval --data DATA --json` on the connected Ray cluster (`ray.init()` first;
    without it Ray starts a local one): the same document, as a dict.

    data: the dataset folder (docs/specification.md section 9), on a file system every node
        mounts at this path.
    models: weight file path(s) as in `Predictor` (None: the built-in demo model).
    passes: M, or a list of them (a row each, as `--passes 1,2,4`); ensembles: per member.
    seed, min_depth, max_depth, name, limit: as the CLI's `eval` options (max_depth: the
        model's by default).
    out: also write every frame's files there, as `bayesdepth predict --out` writes them
        (one M: into `out`; several: into `out/passes_M`).
    workers: actors in the pool, each with its own predictor; num_gpus and num_cpus: Ray
        resources per actor (num_gpus=1 gives each its own GPU).
    batch_size: frames per Ray batch (each returns one merged state per M).
    dropout_p .. adapter: the Predictor's options (adapter: None lets each worker take the
        GPU Ray assigned it, see gpu_adapter).
    """
    import ray

    passes = [passes] if isinstance(passes, int) else list(passes)
    if not passes or any(m < 1 for m in passes):
        raise ValueError(f"passes: expected counts of at least 1, got {passes}")
    if batch_size < 1 or workers < 1:
        raise ValueError(f"batch_size and workers must be at least 1, got {batch_size} and {workers}")
    models = _models_arg(models)
    first = models[0] if isinstance(models, list) else models
    if max_depth is None:
        max_depth = float(bayesdepth.Model.inspect(first)["max_depth_m"])
    depth_range = (float(min_depth), float(max_depth))
    bayesdepth.EvalAccumulator(*depth_range)  # checks the range before any worker starts
    dataset = bayesdepth.Dataset(data)
    frames = len(dataset) if limit is None else min(limit, len(dataset))
    stems = [Path(f).stem for f in dataset.frames[:frames]]
    if out is not None and len(set(stems)) != len(stems):
        raise ValueError(f"{data}: two frames would write the same outputs (frames {dataset.frames[:frames]})")
    predictor = dict(
        dropout_p=dropout_p,
        dropout_sites=dropout_sites,
        aleatoric_c=aleatoric_c,
        batch=batch,
        weights=weights,
        adapter=adapter,
    )
    parts = ray.data.from_items([{"index": i} for i in range(frames)]).map_batches(
        _Worker,
        fn_constructor_kwargs=dict(
            data=os.fspath(data),
            models=models,
            passes=passes,
            seed=seed,
            depth_range=depth_range,
            out=None if out is None else os.fspath(out),
            predictor=predictor,
        ),
        batch_size=batch_size,
        concurrency=workers,
        num_gpus=num_gpus,
        num_cpus=num_cpus,
        batch_format="numpy",
    )
    totals = {m: bayesdepth.EvalAccumulator(*depth_range) for m in passes}
    samples: dict[int, int] = {}
    row_name = name
    for part in parts.iter_rows():
        m = int(part["passes"])
        totals[m].merge(bayesdepth.EvalAccumulator.from_bytes(bytes(part["state"])))
        samples[m] = int(part["samples"])
        row_name = row_name or str(part["name"])
    rows = []
    for m in passes:
        metrics = totals[m].finish()
        if metrics is None:
            raise ValueError(
                f"no valid ground-truth pixel in `{os.fspath(data)}` (range {depth_range[0]} .. {depth_range[1]} m)"
            )
        rows.append({"model": row_name, "passes": m, "samples": samples[m], **metrics})
    return {
        "data": os.fspath(data),
        "range": {"min_m": depth_range[0], "max_m": depth_range[1]},
        "seed": seed,
        "rows": rows,
        "constant_baseline": None,
    }


def main(argv: Optional[Sequence[str]] = None) -> int:
    """`python -m bayesdepth.ray`: evaluate() from a shell."""
    ap = argparse.ArgumentParser(
        prog="python -m bayesdepth.ray",
        description="bayesdepth eval over a dataset folder on a Ray cluster (Ray Data)",
    )
    ap.add_argument("--data", required=True, help="dataset folder (on every node's file system)")
    ap.add_argument("--model", action="append", default=[], help="weight file (repeat for an ensemble)")
    ap.add_argument("--passes", default="16", help="M, or a comma-separated list")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--min-depth", type=float, default=1e-3)
    ap.add_argument("--max-depth", type=float)
    ap.add_argument("--out", help="also write every frame's files here, as `bayesdepth predict --out`")
    ap.add_argument("--json", help="write the metrics document here (as `bayesdepth eval --json`)")
    ap.add_argument("--name")
    ap.add_argument("--limit", type=int)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--gpus-per-worker", type=float, default=0)
    ap.add_argument("--batch-size", type=int, default=4)
    ap.add_argument("--address", help="Ray cluster to join (`auto`: the one `ray start` made here)")
    args = ap.parse_args(argv)
    import ray

    ray.init(address=args.address)
    doc = evaluate(
        args.data,
        args.model or None,
        passes=[int(m) for m in args.passes.split(",")],
        seed=args.seed,
        min_depth=args.min_depth,
        max_depth=args.max_depth,
        out=args.out,
        name=args.name,
        limit=args.limit,
        workers=args.workers,
        num_gpus=args.gpus_per_worker,
        batch_size=args.batch_size,
    )
    text = json.dumps(doc, indent=2)
    if args.json:
        tmp = Path(args.json).with_name(f".{Path(args.json).name}.partial")
        tmp.write_text(text)
        tmp.replace(args.json)
    for row in doc["rows"]:
        d, u = row["depth"], row["uncertainty"]
        print(
            f"{row['model']} M={row['samples']}: abs_rel {d['abs_rel']:.4f}, rmse {d['rmse']:.4f}, "
            f"a1 {d['a1']:.4f}, AUCE {u['auce']:.4f}, AUSE {u['ause_rmse']:.4f} over {row['images']} images"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
