"""Distributed abstraction and synthesis on a Dask LocalCluster against the in-process kernels (issue 13).

One command: ``python benchmarks/bench_distributed.py`` (three grid sizes of the 4-room room-temperature case,
3 interleaved rounds each, medians; about 2-3 minutes on 2 cores) or ``--large`` (one run, at least 10^8
transitions, distributed build and synthesis only, each worker limited to 2 GiB).

Printed: transitions per second (pairs ``N x k`` per second of wall time) of the build and of the synthesis, in
process (Numba kernels, all cores) and on the cluster (2 single-threaded workers on the same cores), their ratio,
the peak resident memory of every worker process, and the exponent of time against states fitted over the three
sizes.  ``os.getloadavg()`` before and after.

``--transport``: the distributed build and synthesis with their inputs sent as recomputable tasks
(``abstraction.distributed.ship``, the default since the fix of the lost-scattered-data failure) against the former
``client.scatter(..., broadcast=True)``, interleaved on the same cluster, medians; in-process runs skipped.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import tempfile
import time

import numpy as np


def _peak_rss():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _case():
    from stochabs_nb.studies.cases import get_case

    try:
        c = get_case("room-temperature")
    except Exception:  # noqa: BLE001 - the case of engineer D; a 4-D linear chain otherwise
        c = None
    return c


def _setup(c, eta):
    return dict(system=c.system, tau=float(c.params["tau"]), eta=eta, mu=c.params.get("mu"))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--large", action="store_true", help="one run with >= 1e8 transitions (distributed only)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--no-baseline", action="store_true", help="--large without the in-process run")
    ap.add_argument("--transport", action="store_true", help="ship (recomputable tasks) vs scatter(broadcast=True)")
    args = ap.parse_args()
    from distributed import Client, LocalCluster

    from stochabs_nb.abstraction import abstract
    from stochabs_nb.abstraction.distributed import abstract_distributed
    from stochabs_nb.synthesis import synthesize
    from stochabs_nb.synthesis.distributed import synthesize_distributed

    print("loadavg before", os.getloadavg())
    c = _case()
    spec, labels = c.spec, dict(c.labels)
    tmp = tempfile.mkdtemp(prefix="bench_dist_")
    cluster = LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, memory_limit="2GiB"
    )
    client = Client(cluster)
    try:
        if args.large:
            eta = 0.1
            # warm-up (not timed): the workers import the package and load the compiled kernels once
            zw = abstract_distributed(**_setup(c, 0.5), client=client, store=f"{tmp}/warm.zarr")
            synthesize_distributed(zw, spec, labels, client=client)
            s = _setup(c, eta)
            t0 = time.perf_counter()
            z = abstract_distributed(**s, successors="nearest", client=client, store=f"{tmp}/large.zarr")
            tb = time.perf_counter() - t0
            P = z.n_states * z.n_inputs
            t0 = time.perf_counter()
            ctl = synthesize_distributed(z, spec, labels, client=client)
            ts = time.perf_counter() - t0
            peaks = client.run(_peak_rss)
            tb_in = ts_in = None
            if not args.no_baseline:  # the in-process kernels on the same model (it fits this machine's memory)
                t0 = time.perf_counter()
                m = abstract(**s, successors="nearest", progress=False)
                tb_in = time.perf_counter() - t0
                t0 = time.perf_counter()
                c1 = synthesize(m, spec, labels)
                ts_in = time.perf_counter() - t0
                assert np.array_equal(c1.strategy, ctl.strategy) and np.array_equal(z.successors, m.successors)
                del m, c1
            print(f"large: {z.n_states} states x {z.n_inputs} inputs = {P:.3g} transitions, {z.n_chunks} blocks")
            print(f"  build  {tb:8.2f} s  {P / tb:.3g} transitions/s")
            print(
                f"  synth  {ts:8.2f} s  {P / ts:.3g} transitions/s  ({ctl.info['n_layers']} layers, "
                f"{ctl.info['n_attractors']} attractors, winning {int(ctl.winning.sum())})"
            )
            if tb_in is not None:
                print(
                    f"  in-process (one run, after): build {tb_in:.2f} s ({P / tb_in:.3g}/s, distributed/in-process "
                    f"{tb_in / tb:.2f}), synthesis {ts_in:.2f} s ({P / ts_in:.3g}/s, ratio {ts_in / ts:.2f}); "
                    "strategies and successors equal"
                )
            print("  worker peak RSS (GiB):", [round(v / 2**30, 3) for v in peaks.values()])
            print("loadavg after", os.getloadavg())
            return
        if args.transport:
            _transport(client, c, spec, labels, tmp, args.rounds)
            print("loadavg after", os.getloadavg())
            return
        etas = [0.30, 0.22, 0.17]
        rows = []
        for eta in etas:
            s = _setup(c, eta)
            m = abstract(**s, successors="nearest", progress=False)  # warm-up: kernels loaded, not timed
            synthesize(m, spec, labels)
            z = abstract_distributed(**s, client=client, store=f"{tmp}/w.zarr", overwrite=True)
            synthesize_distributed(z, spec, labels, client=client)
            P = m.n_states * m.n_inputs
            tb_in, tb_d, ts_in, ts_d = [], [], [], []
            for r in range(args.rounds):  # interleaved
                t0 = time.perf_counter()
                m = abstract(**s, successors="nearest", progress=False)
                tb_in.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                z = abstract_distributed(**s, client=client, store=f"{tmp}/r{r}.zarr", overwrite=True)
                tb_d.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                c1 = synthesize(m, spec, labels)
                ts_in.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                c2 = synthesize_distributed(z, spec, labels, client=client)
                ts_d.append(time.perf_counter() - t0)
                assert np.array_equal(c1.strategy, c2.strategy) and np.array_equal(z.successors, m.successors)
            med = [statistics.median(x) for x in (tb_in, tb_d, ts_in, ts_d)]
            rows.append((eta, m.n_states, P, *med, c2.info["n_layers"]))
            print(
                f"eta={eta:<5} N={m.n_states:>8} P={P:.3g}: build in-process {P / med[0]:.3g}/s, distributed "
                f"{P / med[1]:.3g}/s (ratio {med[0] / med[1]:.2f}); synthesis in-process {P / med[2]:.3g}/s, "
                f"distributed {P / med[3]:.3g}/s (ratio {med[2] / med[3]:.2f}, {c2.info['n_layers']} layers)"
            )
        N = np.array([r[1] for r in rows], float)
        for j, what in ((3, "build in-process"), (4, "build distributed"), (5, "synth in-process"), (6, "synth dist.")):
            t = np.array([r[j] for r in rows])
            k = np.polyfit(np.log(N), np.log(t), 1)[0]
            print(f"time ~ N^{k:.2f}  ({what})")
        peaks = client.run(_peak_rss)
        print("worker peak RSS (GiB):", [round(v / 2**30, 3) for v in peaks.values()])
        print("driver peak RSS (GiB):", round(_peak_rss() / 2**30, 3))
        print("loadavg after", os.getloadavg())
    finally:
        client.close()
        cluster.close()
        shutil.rmtree(tmp, ignore_errors=True)


def _scatter(client, value, name="value"):
    """The former transport: data scattered to the workers present, lost with the last worker holding it."""
    return client.scatter(value, broadcast=True, hash=False)


def _transport(client, c, spec, labels, tmp, rounds):
    from stochabs_nb.abstraction import distributed as AD
    from stochabs_nb.synthesis import distributed as SD

    ship = AD.ship
    ways = {"ship": ship, "scatter": _scatter}

    def use(name):
        AD.ship = SD.ship = ways[name]

    try:
        for eta in (0.30, 0.22, 0.17):
            s = _setup(c, eta)
            t = {(w, p): [] for w in ways for p in ("build", "synth")}
            for r in range(rounds + 1):  # round 0: warm-up, not timed
                for w in ways if r % 2 else reversed(list(ways)):  # interleaved, alternating order
                    use(w)
                    t0 = time.perf_counter()
                    z = AD.abstract_distributed(**s, client=client, store=f"{tmp}/{w}.zarr", overwrite=True)
                    tb = time.perf_counter() - t0
                    t0 = time.perf_counter()
                    ctl = SD.synthesize_distributed(z, spec, labels, client=client)
                    ts = time.perf_counter() - t0
                    if r:
                        t[(w, "build")].append(tb)
                        t[(w, "synth")].append(ts)
            P = z.n_states * z.n_inputs
            med = {k: statistics.median(v) for k, v in t.items()}
            print(
                f"eta={eta:<5} N={z.n_states:>8} P={P:.3g} blocks={z.n_chunks} layers={ctl.info['n_layers']}: "
                f"build ship {med[('ship', 'build')]:.3f} s / scatter {med[('scatter', 'build')]:.3f} s "
                f"(ratio {med[('ship', 'build')] / med[('scatter', 'build')]:.2f}); synthesis ship "
                f"{med[('ship', 'synth')]:.3f} s / scatter {med[('scatter', 'synth')]:.3f} s "
                f"(ratio {med[('ship', 'synth')] / med[('scatter', 'synth')]:.2f}); load {os.getloadavg()[0]:.2f}"
            )
    finally:
        AD.ship = SD.ship = ship
    peaks = client.run(_peak_rss)
    print("worker peak RSS (GiB):", [round(v / 2**30, 3) for v in peaks.values()])


if __name__ == "__main__":
    main()
