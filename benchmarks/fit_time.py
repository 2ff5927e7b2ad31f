"""One fit of a shipped dataset in a fresh process: the first call (which compiles, with an
empty compilation cache) and a second call of the same fit in the same process.

    PYTHONPATH=/path/to/checkout python benchmarks/fit_time.py [OUT.json]

Default options and `jc.fit`'s defaults on forterre_pouliquen_2003_glass (18 points). Run
it at two checkouts one after the other to compare them side by side. Not a test: nothing
here asserts a time.
"""

import json
import pathlib
import sys
import tempfile
import time

import jax

jax.config.update("jax_enable_x64", True)
import jaxchute as jc  # noqa: E402

DATA = pathlib.Path(__file__).resolve().parents[1] / "fits" / "forterre_pouliquen_2003_glass.csv"


def main():
    jc.enable_compilation_cache(tempfile.mkdtemp())
    data = jc.load_hstop_csv(DATA)
    out = {"points": len(data.H_stop)}
    for name in ("first_fit_s", "second_fit_s"):
        t = time.perf_counter()
        res = jc.fit(data)
        out[name] = time.perf_counter() - t
    out["chi2"] = float(res.chi2)
    out["theta_c_deg"] = float(res.theta_c_deg)
    print(json.dumps(out, indent=1))
    if len(sys.argv) > 1:
        pathlib.Path(sys.argv[1]).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
