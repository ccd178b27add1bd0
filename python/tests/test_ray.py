"""bayesdepth.ray on a local Ray cluster against the CLI: the merged metrics equal
`bayesdepth eval --json` to 1e-6 and every per-image file equals `bayesdepth predict`'s.

Ray comes from the project's Python environment (weights_tools/requirements.txt). The tests
skip only where ray cannot be imported, and never where BAYESDEPTH_REQUIRE_RAY=1 (as
scripts/test.sh sets it): there a missing ray fails them.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import bayesdepth

if os.environ.get("BAYESDEPTH_REQUIRE_RAY") == "1":
    import ray
else:
    ray = pytest.importorskip("ray")

import bayesdepth.ray as bray  # noqa: E402  (after the import of ray that may skip)

ROOT = Path(__file__).resolve().parents[2]
CLI = Path(os.environ.get("BAYESDEPTH_CLI", ROOT / "target" / "debug" / "bayesdepth"))
DATA = ROOT / "tests" / "fixtures" / "dataset"


@pytest.fixture(scope="module")
def cluster():
    """A local cluster of 2 CPUs on 127.0.0.1 (no dashboard, nothing beyond this machine)."""
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        _node_ip_address="127.0.0.1",
        log_to_driver=False,
        configure_logging=False,
    )
    ctx = ray.data.DataContext.get_current()
    ctx.enable_progress_bars = False
    yield
    ray.shutdown()


def cli(*args: str) -> None:
    assert CLI.exists(), f"{CLI} is missing: run `cargo build -p bayesdepth-cli` first"
    subprocess.run([str(CLI), *args], check=True, capture_output=True)


def assert_close(got, want, where: str = "doc") -> None:
    """Equal documents: numbers to 1e-6 (f64 sums in another order), everything else exactly."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and got.keys() == want.keys(), (where, got.keys(), want.keys())
        for k in want:
            assert_close(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), (where, len(got), len(want))
        for i, (g, w) in enumerate(zip(got, want)):
            assert_close(g, w, f"{where}[{i}]")
    elif isinstance(want, float) and not isinstance(want, bool):
        assert isinstance(got, (int, float)) and abs(got - want) <= 1e-6, (where, got, want)
    else:
        assert got == want, (where, got, want)


def test_metrics_and_files_equal_the_clis(cluster, tmp_path):
    # Two workers, batches of two frames: three parts, merged on the driver.
    doc = bray.evaluate(DATA, passes=[1, 2], seed=3, out=tmp_path / "ray", workers=2, batch_size=2)
    cli("eval", "--data", str(DATA), "--passes", "1,2", "--seed", "3", "--json", str(tmp_path / "cli.json"))
    want = json.loads((tmp_path / "cli.json").read_text())
    assert [r["images"] for r in doc["rows"]] == [6, 6]
    assert_close(doc, want)
    # The files of M = 2 against `bayesdepth predict` of the same frames, byte for byte.
    frames = sorted((DATA / "rgb").iterdir())
    cli("predict", *map(str, frames), "--passes", "2", "--seed", "3", "--out", str(tmp_path / "cli"))
    ours = sorted(p.name for p in (tmp_path / "ray" / "passes_2").iterdir())
    theirs = sorted(p.name for p in (tmp_path / "cli").iterdir())
    assert ours == theirs and len(ours) == 7 * len(frames), (ours, theirs)
    for name in theirs:
        a = (tmp_path / "ray" / "passes_2" / name).read_bytes()
        b = (tmp_path / "cli" / name).read_bytes()
        assert a == b, f"{name} differs"
    npy = [n for n in theirs if n.endswith(".npy")]
    assert len(npy) == 4 * len(frames)
    assert np.array_equal(np.load(tmp_path / "ray" / "passes_2" / npy[0]), np.load(tmp_path / "cli" / npy[0]))


def test_one_m_writes_into_out_and_a_bad_dataset_is_an_error(cluster, tmp_path):
    doc = bray.evaluate(DATA, passes=1, limit=2, out=tmp_path / "one", workers=1)
    assert doc["rows"][0]["images"] == 2 and doc["rows"][0]["model"] == "demo_cenc"
    assert sorted(p.name for p in (tmp_path / "one").iterdir())[0] == "000000_aleatoric.npy"
    with pytest.raises(OSError, match="intrinsics.json"):
        bray.evaluate(tmp_path / "nowhere")
    with pytest.raises(ValueError, match="passes"):
        bray.evaluate(DATA, passes=0)


def test_ray_gpu_ids_map_to_gpus_in_pci_bus_order():
    gpu = lambda bus, kind="DiscreteGpu", name="NVIDIA H100": {  # noqa: E731
        "name": name, "device_type": kind, "pci_bus_id": bus, "backend": "Vulkan", "driver": ""
    }
    cpu = gpu("", "Cpu", "llvmpipe (LLVM 15.0.6, 256 bits)")
    two = [gpu("0000:9a:00.0"), cpu, gpu("0000:1b:00.0"), gpu("0000:1B:00.0")]
    assert bray.gpu_adapter([], two) is None
    assert bray.gpu_adapter([0], two) == "0000:1b:00.0"
    assert bray.gpu_adapter(["1"], two) == "0000:9a:00.0"
    with pytest.raises(bayesdepth.DeviceError, match="finds 2 GPU"):
        bray.gpu_adapter([2], two)
    # One GPU whose driver gives no bus id: its name; two such: no way to tell them apart.
    assert bray.gpu_adapter([0], [gpu(""), cpu]) == "NVIDIA H100"
    with pytest.raises(bayesdepth.DeviceError, match="PCI bus ids"):
        bray.gpu_adapter([1], [gpu(""), gpu("")])
