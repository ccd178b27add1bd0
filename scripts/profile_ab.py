#!/usr/bin/env python3
"""Per-kernel A/B in one sitting: runs `bayesdepth bench --profile` with each binary in turn,
ROUNDS times, and prints every kernel's fastest GPU time over the rounds, side by side.

The minimum, not the median: on a shared VM a neighbour's load only ever adds time, so the
fastest of several interleaved rounds is the steadiest estimate of what a kernel costs. The
totals of every round are printed too, so that the spread stays visible.

    python3 scripts/profile_ab.py [--rounds 4] [--batch 4] [--size 192x256] BIN [BIN ...]
        [-- extra bench arguments, e.g. --variant CDec]

With --batches 1,4,8 it profiles one binary at each batch instead (interleaved the same way)
and prints every kernel's fastest time divided by the batch: what one MC sample costs in a
lone pass and in a batch, kernel by kernel.

Build the binaries to compare first (scripts/bench_ab.sh leaves the base's in target/ab/).
Only the standard library: it runs outside the weights_tools environment.
"""

import argparse
import re
import subprocess
import sys

TOTAL = re.compile(r"total ([\d.]+) ms")


# How a Winograd conv's stage is named: after its conv (`bench --profile` prints the stages
# indented under the conv's line, which sums them).
STAGE = " / "


def profile(binary, batch, size, extra):
    """{kernel: ms} and the total of one `bench --profile` run; a Winograd conv's stages as
    `conv / stage`."""
    return parse(profile_output(binary, batch, size, extra))


def profile_output(binary, batch, size, extra):
    """What one `bench --profile` run of `binary` prints (one batch of `batch` at `size`)."""
    cmd = [binary, "bench", "--synthetic", "paper", "--size", size, "--passes", "1",
           "--runs", "2", "--batch", str(batch), "--profile", *extra]
    return subprocess.run(cmd, capture_output=True, text=True, check=True).stdout


def parse(out):
    """{kernel: ms} and the total of a `bench --profile` output; a Winograd conv's stages as
    `conv / stage`."""
    kernels, total, inside, columns, conv = {}, None, False, 3, None
    for line in out.splitlines():
        found = TOTAL.search(line)
        if found:
            total, inside = float(found.group(1)), True
            continue
        if line.startswith("kernel"):
            columns = len(line.split()) - 1
            continue
        if not inside or not line.strip():
            continue
        # A kernel line: name (may hold spaces), ms, GFLOP, GFLOP/s and, where the header
        # names it, the time before it (older binaries print no such column).
        words = line.split()
        name, ms = " ".join(words[:-columns]), words[-columns]
        if line.startswith(" "):
            name = f"{conv}{STAGE}{name}"
        else:
            conv = name
        kernels[name] = float(ms)
    if total is None:
        sys.exit("profile_ab: no profile in the output of `bench --profile`")
    return kernels, total


def main():
    args = sys.argv[1:]
    extra = []
    if "--" in args:
        extra = args[args.index("--") + 1:]
        args = args[:args.index("--")]
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--size", default="192x256")
    parser.add_argument("--batches", help="one binary at these batches, per sample")
    parser.add_argument("binaries", nargs="+")
    opts = parser.parse_args(args)
    if opts.batches:
        if len(opts.binaries) != 1:
            sys.exit("profile_ab: --batches takes one binary")
        batches = [int(b) for b in opts.batches.split(",")]
        runs = [(opts.binaries[0], b) for b in batches]
        title = (f"fastest GPU time of each kernel over {opts.rounds} interleaved rounds "
                 f"divided by the batch: ms per MC sample, {opts.size} "
                 f"({' '.join(extra) or 'CEnc'}), {opts.binaries[0]}")
        report(title, runs, [f"B = {b}" for b in batches], batches, "sum per sample", opts,
               extra)
        return
    runs = [(binary, opts.batch) for binary in opts.binaries]
    labels = [f"[{i + 1}]" for i in range(len(runs))]
    title = (f"fastest GPU time of each kernel over {opts.rounds} interleaved rounds, one batch "
             f"of {opts.batch}, {opts.size} ({' '.join(extra) or 'CEnc'}), ms\n" + "\n".join(
                 f"  {label} {binary}" for label, binary in zip(labels, opts.binaries)))
    report(title, runs, labels, [1] * len(runs), "sum of the fastest", opts, extra)


def report(title, runs, labels, divisors, sum_label, opts, extra):
    """Profiles each (binary, batch) of `runs` in turn, opts.rounds times, and prints every
    kernel's fastest time divided by its run's divisor, one column a run."""
    fastest = [dict() for _ in runs]
    totals = [[] for _ in runs]
    order = []
    for _ in range(opts.rounds):
        for i, (binary, batch) in enumerate(runs):
            kernels, total = profile(binary, batch, opts.size, extra)
            totals[i].append(total)
            for name, ms in kernels.items():
                if name not in order:
                    order.append(name)
                fastest[i][name] = min(ms, fastest[i].get(name, float("inf")))
    print(title)
    width = max(28, *(len(name) + 2 for name in order))
    print(f"{'kernel':<{width}}" + "".join(f"{label:>10}" for label in labels))
    for name in order:
        print(f"{name:<{width}}" + "".join(
            f"{f.get(name, float('nan')) / d:>10.2f}" for f, d in zip(fastest, divisors)))
    # The stages are in their conv's time already.
    print(f"{sum_label:<{width}}" + "".join(
        f"{sum(ms for name, ms in f.items() if STAGE not in name) / d:>10.2f}"
        for f, d in zip(fastest, divisors)))
    for label, t in zip(labels, totals):
        print(f"totals {label}: " + ", ".join(f"{x:.1f}" for x in t))


if __name__ == "__main__":
    main()
