"""Cold first answers of two checkouts side by side: for each round and entry point, one
fresh process per checkout with an empty compilation cache (`latency.py`'s worker and
entry points), the checkouts' order reversed every other round (this machine drifts by
1.5x within minutes: only side-by-side times compare).

    python benchmarks/latency_ab.py OLD_CHECKOUT NEW_CHECKOUT "NAME,..." ROUNDS OUT.json [--warm]

Writes {entry point: {checkout: [seconds per round]}}; with `--warm` each round is a pair
[cold, warm]: a second fresh process on the cache the first one filled. Run from outside
any checkout (the worker imports jaxchute from the current directory first). Not a test.
"""

import json
import os
import pathlib
import sys
import tempfile

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import latency  # noqa: E402

DATA = pathlib.Path(__file__).resolve().parents[1] / "fits" / "forterre_pouliquen_2003_glass.csv"


def main():
    old, new, names, rounds, out = sys.argv[1:6]
    warm = "--warm" in sys.argv[6:]
    checkouts = [old, new]
    times: dict = {}
    for r in range(int(rounds)):
        for name in names.split(","):
            for checkout in checkouts if r % 2 == 0 else checkouts[::-1]:
                with tempfile.TemporaryDirectory() as cache:
                    env = {"PYTHONPATH": checkout}
                    code = latency.ENTRY_POINTS[name]
                    rows = [latency._run(code, cache, str(DATA), env) for _ in range(1 + warm)]
                answers = [round(row["answer_s"], 2) for row in rows]
                times.setdefault(name, {}).setdefault(checkout, []).append(
                    answers if warm else answers[0]
                )
                print(name, checkout, " / ".join(f"{a:.2f} s" for a in answers), flush=True)
    pathlib.Path(out).write_text(json.dumps(times, indent=1))


if __name__ == "__main__":
    os.chdir(tempfile.gettempdir())
    main()
