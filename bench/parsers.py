"""Benchmark of the drivers: TFMini parser throughput, multilateration cost and robustness,
Pozyx request/response over a pseudo-terminal.

    python -m bench.parsers [--json FILE] [--quick]

Prints the figures; with --json also writes them to FILE and a PNG beside it (FILE with
.png). --quick runs smaller samples (for a smoke test).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from companion.config import load_config
from sensors.multilateration import multilaterate
from sensors.pozyx import anchors_ned
from sensors.readings import UwbRanges
from sensors.tfmini import HEADER, TfminiParser, encode_frame

SIGMA = 0.05  # m, Pozyx-class ranging noise


def _progress(label: str, done: int, total: int) -> None:
    print(f"\r  {label}: {done}/{total}", end="" if done < total else "\n", flush=True)


def mixed_stream(frames: int, garbage_fraction: float, rng) -> tuple[bytes, int]:
    """Valid frames (random distance/strength) with random garbage bursts making up
    garbage_fraction of the bytes. Garbage holds no 59 59 pair, so every frame is recoverable
    (see sensors/tfmini.py on the 1-in-256 overlap case)."""
    garbage_total = int(round(9 * frames * garbage_fraction / (1 - garbage_fraction)))
    cuts = np.sort(rng.integers(0, frames + 1, size=max(garbage_total // 8, 1)))
    burst_sizes = np.bincount(cuts, minlength=frames + 1)
    per_burst = garbage_total / max(burst_sizes.sum(), 1)
    parts = []
    for i in range(frames + 1):
        n = int(round(burst_sizes[i] * per_burst))
        if n:
            g = rng.integers(0, 256, size=n, dtype=np.uint8).tobytes()
            parts.append(g.replace(HEADER, b"\x00\x59").rstrip(b"\x59"))
        if i < frames:
            parts.append(encode_frame(int(rng.integers(30, 1200)), int(rng.integers(20, 3000))))
    return b"".join(parts), frames


def bench_tfmini(frames: int, chunk: int, rng) -> dict:
    stream, sent = mixed_stream(frames, 0.10, rng)
    parser = TfminiParser("tfmini")
    got = 0
    start = time.perf_counter()
    for i in range(0, len(stream), chunk):
        got += len(parser.feed(stream[i : i + chunk], 0.0))
        if i // chunk % 2000 == 0:
            _progress(f"TFMini parser, {chunk}-byte reads", i, len(stream))
    elapsed = time.perf_counter() - start
    _progress(f"TFMini parser, {chunk}-byte reads", len(stream), len(stream))
    return {
        "chunk_bytes": chunk,
        "frames_sent": sent,
        "frames_recovered": got,
        "garbage_fraction": 1 - 9 * sent / len(stream),
        "frames_per_s": got / elapsed,
        "megabytes_per_s": len(stream) / elapsed / 1e6,
        "sensors_at_100hz_per_core": got / elapsed / 100,
    }


def bench_multilateration(trials: int, rng) -> dict:
    anchors = anchors_ned(load_config().uwb)
    ids = tuple(anchors)
    a = np.array([anchors[i] for i in ids])
    out: dict = {}
    for case in ("clean", "one_+1m_no_prior", "one_+1m_prior_0.1m", "spike_4-8m_no_prior"):
        times, errors, identified = [], [], 0
        for k in range(trials):
            truth = np.array(
                [rng.uniform(-3.5, -0.3), rng.uniform(-1.5, 1.5), rng.uniform(-3.0, -0.5)]
            )
            r = np.linalg.norm(a - truth, axis=1) + rng.normal(0.0, SIGMA, len(ids))
            bad = k % len(ids)
            if case != "clean":
                r[bad] += rng.uniform(4.0, 8.0) if case.startswith("spike") else 1.0
            prior = truth + rng.normal(0.0, 0.1, 3) if "prior_0.1m" in case else None
            ranges = UwbRanges(0.0, ids, tuple(r))
            t0 = time.perf_counter()
            result = multilaterate(ranges, anchors, initial_ned=prior, range_sigma_m=SIGMA)
            times.append(time.perf_counter() - t0)
            if result is None:
                errors.append(np.inf)
                continue
            err = np.linalg.norm(np.asarray(result.position_ned) - truth)
            errors.append(err / (SIGMA * result.gdop))
            expected = () if case == "clean" else (ids[bad],)
            identified += result.rejected_ids == expected
            if k % 100 == 0:
                _progress(f"multilateration {case}", k, trials)
        _progress(f"multilateration {case}", trials, trials)
        errors = np.asarray(errors)
        out[case] = {
            "fixes": trials,
            "mean_us": 1e6 * float(np.mean(times)),
            "p95_us": 1e6 * float(np.percentile(times, 95)),
            "rejection_as_expected": identified / trials,
            "within_4_sigma_gdop": float(np.mean(errors <= 4.0)),
            "median_error_over_sigma_gdop": float(np.median(errors)),
            "_errors": errors,
            "_times": np.asarray(times),
        }
    return out


def bench_pozyx_pty(polls: int) -> dict:
    """Position polls through pyserial on a pty served by the simulated tag (thread)."""
    from sensors.serial_readers import PozyxReader
    from sim.devices import PozyxDevice

    uwb = load_config().uwb
    with PozyxDevice(uwb, polls_until_ready=2) as device:
        device.set_position_ned((-1.0, 0.0, -1.5))
        reader = PozyxReader(device.path, 115200, uwb, "position")
        reader.poll(0.0)  # open, WHO_AM_I
        ok, start = 0, time.perf_counter()
        for i in range(polls):
            ok += len(reader.poll(float(i)))
        elapsed = time.perf_counter() - start
        reader.close()
    return {"polls": polls, "fixes": ok, "ms_per_position_poll": 1e3 * elapsed / polls}


def _plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_err, ax_time) = plt.subplots(1, 2, figsize=(11, 4))
    for case, figures in results["multilateration"].items():
        e = np.sort(np.minimum(figures["_errors"], 50.0))
        ax_err.plot(e, np.arange(1, len(e) + 1) / len(e), label=case)
        ax_time.hist(1e6 * figures["_times"], bins=60, histtype="step", label=case)
    ax_err.axvline(4.0, color="k", lw=0.8, ls="--")
    ax_err.set(xscale="log", xlabel="position error / (sigma GDOP)", ylabel="fraction of fixes")
    ax_err.set_title("multilateration error (sigma 5 cm, 5 anchors)")
    ax_time.set(xlabel="time per fix (us)", ylabel="fixes", title="multilateration cost")
    ax_err.legend(fontsize=8)
    ax_time.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="nwps bench parsers", description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path, help="write the figures to this JSON file (+ .png)")
    parser.add_argument("--quick", action="store_true", help="small samples (smoke test)")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(2021)
    frames = 20_000 if args.quick else 200_000
    trials = 100 if args.quick else 1000

    results = {
        "tfmini": [bench_tfmini(frames, chunk, rng) for chunk in (64, 4096)],
        "multilateration": bench_multilateration(trials, rng),
        "pozyx_pty": bench_pozyx_pty(50 if args.quick else 500),
    }
    for t in results["tfmini"]:
        print(
            f"TFMini parser ({t['chunk_bytes']}-byte reads, {100 * t['garbage_fraction']:.0f}% "
            f"garbage): {t['frames_per_s']:,.0f} frames/s, {t['megabytes_per_s']:.2f} MB/s, "
            f"recovered {t['frames_recovered']}/{t['frames_sent']}"
        )
    for case, m in results["multilateration"].items():
        print(
            f"multilateration {case}: {m['mean_us']:.0f} us/fix (p95 {m['p95_us']:.0f}), "
            f"rejection as expected {100 * m['rejection_as_expected']:.1f}%, "
            f"within 4 sigma*GDOP {100 * m['within_4_sigma_gdop']:.1f}%"
        )
    p = results["pozyx_pty"]
    print(
        f"Pozyx over pty: {p['ms_per_position_poll']:.2f} ms per position poll ({p['fixes']} fixes)"
    )

    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        _plot(results, args.json.with_suffix(".png"))
        for m in results["multilateration"].values():
            del m["_errors"], m["_times"]
        args.json.write_text(json.dumps(results, indent=2))
        print(f"wrote {args.json} and {args.json.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
