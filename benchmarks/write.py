"""What the safe writer and the manifest check cost, against naive peers in the same run.

* ``emit.write`` of the default model folder (13 files, each to a temporary file and
  ``os.replace``, stale files, manifest last) against a plain ``Path.write_bytes`` of the
  same files, into a fresh folder and over an existing one whose files all changed;
* ``load_model(folder)`` (manifest: sha256 of every file, then import and the matrix
  check) against ``manifest.verify`` alone, i.e. the share of the check.

    python benchmarks/write.py [--repeat 50]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from flexrail import manifest
from flexrail.emit import write
from flexrail.runtime.model import load_model

ROOT = Path(__file__).resolve().parents[1]


def median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=50)
    args = ap.parse_args()
    files = {str(p.relative_to(ROOT / "generated")): p.read_bytes()
             for p in sorted((ROOT / "generated").rglob("*"))
             if p.is_file() and "__pycache__" not in p.parts}
    other = {k: v + b"\n" for k, v in files.items() if k != manifest.NAME}
    other[manifest.NAME] = manifest.render(other, "h", "0", "x").encode()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        count = iter(range(10 ** 9))

        def fresh_write():
            write(files, tmp / f"w{next(count)}")

        def fresh_naive():
            out = tmp / f"n{next(count)}"
            for rel, data in files.items():
                (out / rel).parent.mkdir(parents=True, exist_ok=True)
                (out / rel).write_bytes(data)

        flip = {"i": 0}

        def over_write():
            flip["i"] ^= 1
            write((files, other)[flip["i"]], tmp / "over")

        def over_naive():
            flip["i"] ^= 1
            for rel, data in (files, other)[flip["i"]].items():
                (tmp / "over_n" / rel).parent.mkdir(parents=True, exist_ok=True)
                (tmp / "over_n" / rel).write_bytes(data)

        rows = [("new folder", median_time(fresh_write, args.repeat),
                 median_time(fresh_naive, args.repeat)),
                ("over a folder, every file changed", median_time(over_write, args.repeat),
                 median_time(over_naive, args.repeat))]
        print(f"{len(files)} files, {sum(map(len, files.values())) / 1e3:.0f} kB")
        print(f"{'write':<36}{'emit.write':>12}{'write_bytes':>13}{'ratio':>8}")
        for name, a, b in rows:
            print(f"{name:<36}{a * 1e3:10.2f} ms{b * 1e3:10.2f} ms{a / b:7.1f}x")
        model = tmp / "model"
        shutil.copytree(ROOT / "generated", model, ignore=shutil.ignore_patterns("__pycache__"))
        t_load = median_time(lambda: load_model(model), max(5, args.repeat // 5))
        t_verify = median_time(lambda: manifest.verify(model, str(model)), args.repeat)
        print(f"load_model {t_load * 1e3:.1f} ms, of which the manifest check "
              f"{t_verify * 1e3:.2f} ms ({100 * t_verify / t_load:.1f} %)")


if __name__ == "__main__":
    main()
