"""Side by side with SCOTS v0.2 on the DC motor (issue 12): abstraction, and game synthesis on one shared relation.

Run ``python benchmarks/bench_scots.py --scots PATH`` where ``PATH`` is the ``src/`` folder of a SCOTS v0.2 source tree
(Rungger and Zamani, HSCC 2016; https://gitlab.lrz.de/hcs/scots, BSD-3; not shipped here, its code stays out of this
repository; ``SCOTS_SRC`` may name it instead).  Needs ``g++`` (C++11).  Options: ``--rounds K`` (default 3),
``--grid paper|coarse`` (the paper's ``eta = 0.01``: 1001^2 states x 11 inputs, or ``eta = 0.02``), ``--work DIR``
(where the drivers are compiled and the relation is written; default a temporary folder), ``--synthesis-only``
(skip the abstraction rounds: the models are built once, untimed).

What is measured, in interleaved rounds (medians, load average printed; the machine may be shared):

1. **Abstraction of the same grid.**  stochabs_nb's ``"nearest"`` and ``"all"`` builds against SCOTS's
   ``Abstraction::compute_gb`` (growth bound ``r(tau) = e^{L tau} eta/2`` with ``L`` the Metzler matrix of ``A``;
   the post computed exactly as ``e^{A tau} x + Gamma u`` in the driver, which can only make SCOTS faster than its
   usual Runge-Kutta integration), each in its own process for SCOTS (time inside the driver, ``std::chrono``; peak
   memory ``VmHWM`` of the driver).  The relations differ (SCOTS: every cell the growth-bound box meets; stochabs_nb
   ``"all"``: every lattice point within ``eta`` plus the rounding bound of the exact post); their transition counts
   are printed.
2. **Game synthesis on one shared relation.**  stochabs_nb's ``"all"`` relation (and ``"nearest"``) is written in
   SCOTS's own layout (``m_no_post``, ``m_no_pre``, ``m_pre_ptr``, ``m_pre``; a pair whose row holds the
   out-of-domain sink gets no posts, which SCOTS's solvers treat as never usable, as stochabs_nb does) and solved by
   SCOTS's ``solve_invariance_game`` / ``solve_reachability_game`` against ``stochabs_nb.synthesize`` on the same
   model, the same labels (the states whose centre lies in ``W`` / ``Z``):

   * ``G Z`` against SCOTS invariance of ``Z``;
   * ``Z U (W & Z)`` against SCOTS reachability of ``W`` avoiding ``not Z``;
   * ``F G W & G Z`` (the case's specification) against SCOTS reachability of ``Inv(W & Z)`` avoiding ``not Z``
     (invariance then reachability: SCOTS v0.2 has no persistence solver; for a non-deterministic relation this is a
     subset of the winning region of ``F G W & G Z``).

   SCOTS's reachability solver leaves the target's own states out of its winning domain (no input is needed there);
   they are added back before the comparison.  Its reachability stops at ``W``, while stochabs_nb's runs are
   infinite (the out-of-domain sink loses after ``W`` too: its controller keeps the system in the domain forever and
   holds a strategy for every state of the accepting layer), so ``Z U (W & Z)`` is also timed against SCOTS on that
   same problem: ``solve_invariance_game`` of the whole domain, then reachability of ``W & Z`` inside it.
   The winning sets are compared state by state and printed as
   "identical" or with the number of differing states.
   stochabs_nb's time is the whole ``synthesize`` call (specification translated by Spot, product, game, strategy);
   SCOTS's is its solver calls alone (the relation is read from disk before the clock starts).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import struct
import subprocess
import sys
import tempfile
import time

import numpy as np
import scipy.linalg

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import stochabs_nb  # noqa: E402
from stochabs_nb import synthesis as S  # noqa: E402
from stochabs_nb.studies import cases  # noqa: E402

GRIDS = {"paper": 0.01, "coarse": 0.02}
TAU, MU = 0.01, 0.1

_COMMON = r"""
#include <chrono>
#include <cstdio>
#include <cstdint>
#include <fstream>
#include <iostream>
#include <string>
#include <cstdlib>
#include <vector>
#include <sys/resource.h>
#include "scots.hh"
using abs_type = scots::abs_type;
static double now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
/* peak resident memory of this process (VmHWM: reset by exec, unlike getrusage's ru_maxrss, which a child of a
   large Python process inherits from it on Linux) */
static long maxrss_kb() {
  std::ifstream st("/proc/self/status");
  std::string line;
  while (std::getline(st, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::atol(line.c_str() + 6);
  struct rusage u; getrusage(RUSAGE_SELF, &u); return u.ru_maxrss;
}
"""

_ABS = (
    _COMMON
    + r"""
#include <array>
using state_type = std::array<double, 2>;
using input_type = std::array<double, 1>;
int main(int argc, char** argv) {
  const double eta_s = std::atof(argv[1]);
  const double PHI[4] = {%(phi)s}, GAM[2] = {%(gam)s}, RAD[4] = {%(rad)s};
  const double W_lo[2] = {%(w_lo)s}, W_hi[2] = {%(w_hi)s}, Z_lo[2] = {%(z_lo)s}, Z_hi[2] = {%(z_hi)s};
  auto post = [&](state_type& x, const input_type& u) noexcept {
    const double a = PHI[0] * x[0] + PHI[1] * x[1] + GAM[0] * u[0];
    const double b = PHI[2] * x[0] + PHI[3] * x[1] + GAM[1] * u[0];
    x[0] = a; x[1] = b;
  };
  auto radius = [&](state_type& r, const state_type&, const input_type&) noexcept {
    const double a = RAD[0] * r[0] + RAD[1] * r[1], b = RAD[2] * r[0] + RAD[3] * r[1];
    r[0] = a; r[1] = b;
  };
  state_type lb = {{%(d_lo)s}}, ub = {{%(d_hi)s}}, eta = {{eta_s, eta_s}};
  scots::UniformGrid ss(2, lb, ub, eta);
  scots::UniformGrid is(1, input_type{{%(u_lo)s}}, input_type{{%(u_hi)s}}, input_type{{%(mu)s}});
  scots::TransitionFunction tf;
  scots::Abstraction<state_type, input_type> abs(ss, is);
  abs.verbose_off();
  double t0 = now();
  abs.compute_gb(tf, post, radius);
  double t_abs = now() - t0;
  auto inbox = [&](const abs_type& i, const double* lo, const double* hi) {
    state_type x; ss.itox(i, x);
    return lo[0] <= x[0] && x[0] <= hi[0] && lo[1] <= x[1] && x[1] <= hi[1];
  };
  auto wz = [&](const abs_type& i) { return inbox(i, W_lo, W_hi) && inbox(i, Z_lo, Z_hi); };
  auto notz = [&](const abs_type& i) { return !inbox(i, Z_lo, Z_hi); };
  t0 = now();
  scots::WinningDomain inv = scots::solve_invariance_game(tf, wz);
  auto in_inv = [&](const abs_type& i) { return inv.is_winning(i); };
  scots::WinningDomain win = scots::solve_reachability_game(tf, in_inv, notz);
  double t_syn = now() - t0;
  unsigned long long n_win = 0;
  for (abs_type i = 0; i < ss.size(); i++) n_win += win.is_winning(i) || inv.is_winning(i);
  std::printf("{\"states\": %%llu, \"inputs\": %%llu, \"abs_s\": %%.6f, \"syn_s\": %%.6f, \"transitions\": %%llu, "
              "\"winning\": %%llu, \"maxrss_kb\": %%ld}\n",
              (unsigned long long)ss.size(), (unsigned long long)is.size(), t_abs, t_syn,
              (unsigned long long)tf.get_no_transitions(), n_win, maxrss_kb());
  return 0;
}
"""
)

_GAMES = (
    _COMMON
    + r"""
int main(int argc, char** argv) {
  std::ifstream in(argv[1], std::ios::binary);
  uint64_t hdr[3];
  in.read(reinterpret_cast<char*>(hdr), sizeof hdr);
  const uint64_t N = hdr[0], M = hdr[1], T = hdr[2];
  scots::TransitionFunction tf;
  tf.m_no_states = N; tf.m_no_inputs = M; tf.m_no_transitions = T;
  tf.m_no_post.reset(new abs_type[N * M]); tf.m_no_pre.reset(new abs_type[N * M]);
  tf.m_pre_ptr.reset(new scots::abs_ptr_type[N * M]); tf.m_pre.reset(new abs_type[T]);
  in.read(reinterpret_cast<char*>(tf.m_no_post.get()), N * M * sizeof(abs_type));
  in.read(reinterpret_cast<char*>(tf.m_no_pre.get()), N * M * sizeof(abs_type));
  in.read(reinterpret_cast<char*>(tf.m_pre_ptr.get()), N * M * sizeof(scots::abs_ptr_type));
  in.read(reinterpret_cast<char*>(tf.m_pre.get()), T * sizeof(abs_type));
  std::vector<uint8_t> W(N), Z(N);
  in.read(reinterpret_cast<char*>(W.data()), N);
  in.read(reinterpret_cast<char*>(Z.data()), N);
  if (!in) { std::fprintf(stderr, "short relation file\n"); return 3; }
  auto z = [&](const abs_type& i) { return Z[i] != 0; };
  auto notz = [&](const abs_type& i) { return Z[i] == 0; };
  auto w = [&](const abs_type& i) { return W[i] != 0; };
  auto wz = [&](const abs_type& i) { return W[i] != 0 && Z[i] != 0; };
  std::vector<uint8_t> out(4 * N);
  double t0 = now();
  scots::WinningDomain a = scots::solve_invariance_game(tf, z);
  double t_inv = now() - t0;
  t0 = now();
  scots::WinningDomain b = scots::solve_reachability_game(tf, w, notz);
  double t_reach = now() - t0;
  t0 = now();
  scots::WinningDomain c0 = scots::solve_invariance_game(tf, wz);
  auto in_c0 = [&](const abs_type& i) { return c0.is_winning(i); };
  scots::WinningDomain c = scots::solve_reachability_game(tf, in_c0, notz);
  double t_rs = now() - t0;
  /* the problem stochabs_nb solves for Z U (W & Z) on infinite runs: reach W & Z avoiding not Z, then stay in the
     domain forever (the invariance of the whole domain D first, the target restricted to it) */
  t0 = now();
  auto anywhere = [](const abs_type&) { return true; };
  scots::WinningDomain d = scots::solve_invariance_game(tf, anywhere);
  auto wz_d = [&](const abs_type& i) { return wz(i) && d.is_winning(i); };
  scots::WinningDomain e = scots::solve_reachability_game(tf, wz_d, notz);
  double t_rd = now() - t0;
  for (uint64_t i = 0; i < N; i++) {
    /* SCOTS's reachability leaves the target's own states out of its domain (no input is needed there) */
    out[i] = a.is_winning(i); out[N + i] = b.is_winning(i) || wz(i);
    out[2 * N + i] = c.is_winning(i) || c0.is_winning(i);
    out[3 * N + i] = e.is_winning(i) || wz_d(i);
  }
  std::ofstream o(argv[2], std::ios::binary);
  o.write(reinterpret_cast<const char*>(out.data()), out.size());
  std::printf("{\"inv_s\": %%.6f, \"reach_s\": %%.6f, \"reach_stay_s\": %%.6f, \"reach_dom_s\": %%.6f, "
              "\"maxrss_kb\": %%ld}\n", t_inv, t_reach, t_rs, t_rd, maxrss_kb());
  return 0;
}
"""
)

SPECS = (("G Z", "inv_s", 0), ("Z U (W & Z)", "reach_s", 1), ("F G W & G Z", "reach_stay_s", 2))
#: SCOTS on the problem stochabs_nb solves for the until: Inv(D) first (stay in the domain after W), then reach
SAME_PROBLEM = (("Z U (W & Z)", "reach_dom_s", 3),)


def _fmt(values) -> str:
    return ", ".join(repr(float(v)) for v in np.ravel(values))


def _constants(case, eta: float) -> dict:
    sys_ = case.system
    A, B = np.asarray(sys_.A, float), np.asarray(sys_.B, float)
    n, m = B.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = A * TAU, B * TAU
    E = scipy.linalg.expm(big)
    phi, gam = E[:n, :n], E[:n, n:]
    L = np.abs(A)
    np.fill_diagonal(L, np.diag(A))  # the Metzler matrix of the growth bound
    rad = scipy.linalg.expm(L * TAU)
    W, Z, D, U = case.labels["W"], case.labels["Z"], sys_.D, sys_.U
    return dict(
        phi=_fmt(phi),
        gam=_fmt(gam[:, 0]),
        rad=_fmt(rad),
        w_lo=_fmt(W.lo),
        w_hi=_fmt(W.hi),
        z_lo=_fmt(Z.lo),
        z_hi=_fmt(Z.hi),
        d_lo=_fmt(D.lo),
        d_hi=_fmt(D.hi),
        u_lo=_fmt(U.lo),
        u_hi=_fmt(U.hi),
        mu=repr(MU),
    )


def _compile(src: str, name: str, scots: str, work: str) -> str:
    cc = os.path.join(work, name + ".cc")
    exe = os.path.join(work, name)
    with open(cc, "w") as fh:
        fh.write(src)
    cmd = ["g++", "-O3", "-march=native", "-DNDEBUG", "-std=c++11", "-I", scots, cc, "-o", exe]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"compiling {cc} failed:\n{r.stderr[-4000:]}")
    return exe


def _run_json(cmd) -> dict:
    import json

    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"{cmd[0]} failed ({r.returncode}):\n{r.stderr[-4000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def _rows(model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The relation as (source, input, successor) triples; pairs whose row holds the sink (-1) are left out."""
    N, M = model.successors.shape
    if model.successors_mode == "nearest":
        succ = model.successors.reshape(-1).astype(np.int64)
        ok = succ >= 0
        pairs = np.flatnonzero(ok)
        return pairs // M, pairs % M, succ[ok]
    indptr, indices = np.asarray(model.post_indptr), np.asarray(model.post_indices, np.int64)
    counts = np.diff(indptr)
    row = np.repeat(np.arange(N * M, dtype=np.int64), counts)
    sink_rows = np.unique(row[indices < 0])
    keep = ~np.isin(row, sink_rows)
    row, succ = row[keep], indices[keep]
    return row // M, row % M, succ


def _write_relation(model, W: np.ndarray, Z: np.ndarray, path: str) -> int:
    """Write the relation in SCOTS's layout (pre lists by successor and input); returns the transition count."""
    N, M = model.successors.shape
    src, inp, succ = _rows(model)
    no_post = np.bincount(src * M + inp, minlength=N * M).astype(np.uint32)
    key = succ * M + inp
    order = np.argsort(key, kind="stable")
    no_pre = np.bincount(key, minlength=N * M).astype(np.uint32)
    pre_ptr = np.zeros(N * M, np.uint64)
    np.cumsum(no_pre[:-1], out=pre_ptr[1:])
    pre = src[order].astype(np.uint32)
    with open(path, "wb") as fh:
        fh.write(struct.pack("<3Q", N, M, pre.size))
        for a in (no_post, no_pre, pre_ptr, pre, W.astype(np.uint8), Z.astype(np.uint8)):
            fh.write(np.ascontiguousarray(a).tobytes())
    return int(pre.size)


def _peak_rss_kb() -> int:
    import resource

    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


def _print_abstraction(args, times, scots_info, n_near, n_all) -> None:
    """The abstraction table: SCOTS's ``compute_gb`` against the ``"nearest"`` and ``"all"`` builds (medians)."""
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"\nAbstraction, medians of {args.rounds} interleaved rounds (load {os.getloadavg()[0]:.2f}):")
    print(
        f"  SCOTS compute_gb       {med['scots']:8.3f} s  {scots_info['transitions']:>12,} transitions  "
        f"peak {scots_info['maxrss_kb'] / 2**20:.2f} GiB"
    )
    for mode, n_t in (("nearest", n_near), ("all", n_all)):
        print(
            f"  stochabs_nb {mode:<10s} {med[mode]:8.3f} s  {n_t:>12,} transitions  "
            f"(SCOTS / this = {med['scots'] / med[mode]:.1f}x)"
        )
    print(
        f"  SCOTS's own synthesis of Inv(W & Z) then reach avoiding not Z: {scots_info['syn_s']:.3f} s, "
        f"{scots_info['winning']:,} winning states"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scots", default=os.environ.get("SCOTS_SRC"), help="SCOTS v0.2's src/ folder")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--grid", choices=sorted(GRIDS), default="paper")
    ap.add_argument("--work", default=None)
    ap.add_argument(
        "--synthesis-only",
        action="store_true",
        help="skip the abstraction rounds (each model built once, untimed) and time the game synthesis only",
    )
    args = ap.parse_args(argv)
    if not args.scots or not os.path.isfile(os.path.join(args.scots, "scots.hh")):
        print(
            "bench_scots: give --scots PATH, the src/ folder of a SCOTS v0.2 source tree (with scots.hh), e.g. "
            "`git clone https://gitlab.lrz.de/hcs/scots && python benchmarks/bench_scots.py --scots scots/src`.",
            file=sys.stderr,
        )
        return 2
    if shutil.which("g++") is None:
        print("bench_scots: needs g++ (C++11) on the PATH.", file=sys.stderr)
        return 2
    work = args.work or tempfile.mkdtemp(prefix="bench_scots_")
    os.makedirs(work, exist_ok=True)
    eta = GRIDS[args.grid]
    case = cases.get_case("dc-motor")
    print(f"DC motor, eta = {eta}, tau = {TAU}, mu = {MU}; load average {os.getloadavg()}; work folder {work}")
    consts = _constants(case, eta)
    abs_exe = _compile(_ABS % consts, "scots_dc_abstraction", args.scots, work)
    games_exe = _compile(_GAMES % {}, "scots_games", args.scots, work)

    def build(mode):
        return stochabs_nb.abstract(case.system, tau=TAU, eta=eta, mu=MU, successors=mode, progress=False)

    build("nearest"), build("all")  # compile the kernels (not timed)
    times = {"nearest": [], "all": [], "scots": []}
    scots_info = None
    for _ in range(0 if args.synthesis_only else args.rounds):
        for mode in ("nearest", "all"):
            t0 = time.perf_counter()
            build(mode)
            times[mode].append(time.perf_counter() - t0)
        scots_info = _run_json([abs_exe, repr(eta)])
        times["scots"].append(scots_info["abs_s"])
    models = {mode: build(mode) for mode in ("nearest", "all")}
    models["all"] = models["all"].with_csr()
    n_all = int(models["all"].post_indices.size)
    n_near = int((models["nearest"].successors >= 0).sum())
    if args.synthesis_only:
        print(f"\nAbstraction not timed (--synthesis-only): {n_near:,} nearest and {n_all:,} 'all' transitions")
    else:
        _print_abstraction(args, times, scots_info, n_near, n_all)

    labels = case.labels
    W = models["nearest"].region(labels["W"])
    Z = models["nearest"].region(labels["Z"])
    S.warm_up()
    for mode in ("nearest", "all"):
        model = models[mode]
        rel = os.path.join(work, f"relation_{mode}.bin")
        n_t = _write_relation(model, W, Z, rel)
        out = os.path.join(work, f"winning_{mode}.bin")
        ours = {spec: [] for spec, _, _ in SPECS}
        theirs = {key: [] for _, key, _ in SPECS}
        ctrl = {}
        for _ in range(args.rounds):
            for spec, _, _ in SPECS:
                t0 = time.perf_counter()
                used = {k: v for k, v in labels.items() if k in spec.replace("(", " ").replace(")", " ").split()}
                ctrl[spec] = S.synthesize(model, spec, used)
                ours[spec].append(time.perf_counter() - t0)
            info = _run_json([games_exe, rel, out])
            for _, key, _ in SPECS + SAME_PROBLEM:
                theirs.setdefault(key, []).append(info[key])
        won = np.fromfile(out, np.uint8).reshape(4, -1).astype(bool)
        print(
            f"\nGame synthesis on the shared {mode!r} relation ({n_t:,} transitions; medians of {args.rounds} "
            f"interleaved rounds, load {os.getloadavg()[0]:.2f}; SCOTS peak {info['maxrss_kb'] / 2**20:.2f} GiB):"
        )
        for row, (spec, key, k) in enumerate(SPECS + SAME_PROBLEM):
            if row == len(SPECS):
                print("  SCOTS on the same problem as stochabs_nb (invariance of the whole domain, then reach):")
            mine = np.asarray(ctrl[spec].initial_winning, bool)
            diff = int((mine != won[k]).sum())
            same = (
                "identical"
                if diff == 0
                else f"{diff:,} states differ (stochabs_nb {mine.sum():,}, SCOTS {won[k].sum():,})"
            )
            t_o, t_s = statistics.median(ours[spec]), statistics.median(theirs[key])
            print(
                f"  {spec:<14s} stochabs_nb {t_o:7.3f} s   SCOTS {t_s:7.3f} s   SCOTS / this = {t_s / t_o:5.2f}x   "
                f"winning sets: {same}"
            )
    print(f"\nthis process's peak memory {_peak_rss_kb() / 2**20:.2f} GiB (both models and their CSR together)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
