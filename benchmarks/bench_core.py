"""Benchmark of the core analysis (issue 2): certify + design for both case studies, and design per call.

Run: ``python benchmarks/bench_core.py``.  Prints medians over repeated runs and ratios against
the targets (certify + design for both cases < 2 s after imports; design with a cached
certificate < 20 ms per call) and against an uncached design measured in the same run.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from stochabs_nb import cases
from stochabs_nb.certificates import certify
from stochabs_nb.bisimulation import design


def _both_cases():
    out = []
    for c in (cases.pendulum(), cases.dc_motor()):
        p = c.params
        cert = certify(c.system, p["q"], V_scale=p["V_scale"], check_pairs=0)
        d = design(c.system, cert, p["tau"], p["epsilon"], mu=p["mu"], theorem=p["theorem"])
        out.append(d)
    return out


def main(repeats: int = 5) -> None:
    _both_cases()  # warm-up: solver set-up, imports inside cvxpy
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        _both_cases()
        times.append(time.perf_counter() - t)
    med = statistics.median(times)
    print(
        f"certify + design, both case studies: median {med * 1e3:.1f} ms over {repeats} runs "
        f"(target 2000 ms: {med / 2.0:.3f} of the budget)"
    )

    for c in (cases.pendulum(), cases.dc_motor()):
        p = c.params
        cert = certify(c.system, p["q"], V_scale=p["V_scale"], check_pairs=0)
        eps = np.linspace(p["epsilon"], 3 * p["epsilon"], 200)
        design(c.system, cert, p["tau"], eps[0], mu=p["mu"], theorem=p["theorem"])
        ts = []
        for e in eps:
            t = time.perf_counter()
            design(c.system, cert, p["tau"], e, mu=p["mu"], theorem=p["theorem"])
            ts.append(time.perf_counter() - t)
        taus = np.linspace(p["tau"], 2 * p["tau"], 30)
        tt = []
        for tau in taus:  # each new tau recomputes the moment bound (uncached)
            t = time.perf_counter()
            design(c.system, cert, tau, p["epsilon"], mu=p["mu"], theorem=p["theorem"])
            tt.append(time.perf_counter() - t)
        m_eps, m_tau = statistics.median(ts), statistics.median(tt)
        print(
            f"{c.name:9s} design per call, cached h (epsilon changes): median {m_eps * 1e3:.3f} ms "
            f"(target 20 ms: {m_eps / 0.02:.4f}); new tau (h recomputed): median {m_tau * 1e3:.2f} ms "
            f"(target 20 ms: {m_tau / 0.02:.3f}); cached/uncached ratio {m_eps / m_tau:.3f}"
        )


if __name__ == "__main__":
    main()
