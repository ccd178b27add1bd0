#!/usr/bin/env python3
"""Where a lone pass loses to PyTorch, piece by piece, in one sitting: alternates `bayesdepth
bench --profile` (GPU timestamps of each kernel) with `weights_tools/bench_torch.py --profile`
(the host's clock around the same piece of the reference model on the CPU) ROUNDS times, and
prints each kernel's fastest time on both sides and their ratio.

    python3 scripts/profile_vs_torch.py [--rounds 4] [--batch 1] [--size 192x256]
        [--bin target/release/bayesdepth] [--threads 2]

A piece is what one of bayesdepth's kernels computes: a conv with its batch norm, activation,
dropout and residual (PyTorch runs them as ops of their own, bayesdepth in the conv's
epilogue), a decoder conv with the upsample and concatenation of its input, the head with its
activations (bayesdepth's also folds the sample into the Welford accumulators). PyTorch draws
its dropout masks with its own generator, as `bench_compare.sh` times it. Kernels with no
PyTorch piece (the preprocess, the finalize) are counted in bayesdepth's sum only. The sums
leave out what lies between the pieces: on bayesdepth's side the gaps between kernels (`bench
--profile` prints them), on PyTorch's the Python between two ticks (a few microseconds).

Needs the weights_tools environment (`bash weights_tools/setup_venv.sh`) and a release build.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

from profile_ab import STAGE, profile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def venv_python():
    """The weights_tools environment's python (made where it is missing)."""
    out = subprocess.run(["bash", os.path.join(ROOT, "weights_tools", "setup_venv.sh")],
                         capture_output=True, text=True, check=True).stdout
    return out.strip().splitlines()[-1]


def torch_profile(python, batch, size, threads, runs):
    """{piece: ms}, the fastest of `runs`, of one bench_torch.py --profile run."""
    with tempfile.NamedTemporaryFile(suffix=".json") as f:
        cmd = [python, os.path.join(ROOT, "weights_tools", "bench_torch.py"), "--profile",
               "--size", size, "--batch", str(batch), "--runs", str(runs), "--threads",
               str(threads), "--json", f.name]
        subprocess.run(cmd, capture_output=True, text=True, check=True)
        out = json.load(open(f.name))
    return {name: s * 1e3 for name, s in out["profile"].items()}, out["min_s"] * 1e3


def piece(kernel):
    """The PyTorch piece of a bayesdepth kernel's name (`dec.head0 + welford`: `dec.head0`)."""
    return kernel.split(" + ")[0]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--size", default="192x256")
    parser.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "bayesdepth"))
    parser.add_argument("--threads", type=int, default=os.cpu_count(),
                        help="PyTorch's threads (default: the CPUs, as bench_compare.sh)")
    opts = parser.parse_args()
    if opts.rounds < 1:
        sys.exit("profile_vs_torch: --rounds must be at least 1")
    python = venv_python()
    ours, theirs, totals = {}, {}, ([], [])
    for _ in range(opts.rounds):
        kernels, total = profile(opts.bin, opts.batch, opts.size, [])
        pieces, whole = torch_profile(python, opts.batch, opts.size, opts.threads, 3)
        totals[0].append(total)
        totals[1].append(whole)
        for name, ms in kernels.items():
            if STAGE not in name:
                ours[name] = min(ms, ours.get(name, float("inf")))
        for name, ms in pieces.items():
            theirs[name] = min(ms, theirs.get(name, float("inf")))
    unmatched = set(theirs) - {piece(k) for k in ours}
    if unmatched:
        sys.exit(f"profile_vs_torch: PyTorch pieces with no bayesdepth kernel: {sorted(unmatched)}")
    print(f"fastest time of each piece over {opts.rounds} interleaved rounds, one batch of "
          f"{opts.batch}, {opts.size} (CEnc), ms: bayesdepth ({opts.bin}, GPU timestamps) "
          f"against PyTorch on the CPU ({opts.threads} threads, the host's clock)")
    print(f"{'kernel':<28}{'bayesdepth':>11}{'pytorch':>10}{'ratio':>8}{'ahead':>9}")
    for name, ms in ours.items():
        other = theirs.get(piece(name))
        if other is None:
            print(f"{name:<28}{ms:>11.2f}{'-':>10}{'-':>8}{ms:>9.2f}")
        else:
            print(f"{name:<28}{ms:>11.2f}{other:>10.2f}{ms / other:>8.2f}{ms - other:>9.2f}")
    a, b = sum(ours.values()), sum(theirs.values())
    print(f"{'sum of the fastest':<28}{a:>11.2f}{b:>10.2f}{a / b:>8.2f}{a - b:>9.2f}")
    print("'ahead': bayesdepth's time less PyTorch's (positive where PyTorch is faster)")
    print("kernel totals (bayesdepth): " + ", ".join(f"{t:.1f}" for t in totals[0]))
    print("fastest whole pass of each round (PyTorch): " + ", ".join(f"{t:.1f}" for t in totals[1]))


if __name__ == "__main__":
    main()
