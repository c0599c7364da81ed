"""Write (and execute) the notebooks of this folder from the cell lists below.

The notebooks are thin: every cell calls the ``stochabs_nb`` package.  Cells whose first line is
``# NBVAL_CHECK_OUTPUT`` print the key deterministic numbers (state counts, epsilon bounds, winning-region sizes,
rounded); ``pytest --nbval-lax notebooks/`` (tests/test_notebooks.py) re-runs the notebooks and compares those outputs.

Usage::

    python notebooks/make_notebooks.py            # write and execute all notebooks (stores outputs)
    python notebooks/make_notebooks.py 02 03      # only the notebooks whose name starts with 02 or 03
    python notebooks/make_notebooks.py --no-exec  # write without executing

Execution uses nbclient in a fresh kernel per notebook; a notebook whose run produced an error output is not saved.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent
CHECK = "# NBVAL_CHECK_OUTPUT\n"


def md(text: str):
    return ("md", text.strip("\n"))


def code(text: str, check: bool = False):
    return ("code", (CHECK if check else "") + text.strip("\n"))


SETUP = code("""
import numpy as np
import stochabs_nb as sab
from stochabs_nb import cases
from stochabs_nb.bisimulation import design
np.set_printoptions(precision=5, suppress=True)
""")

NOTEBOOKS: dict[str, list] = {}

# ---------------------------------------------------------------------------------------------------- 00
NOTEBOOKS["00_dashboard"] = [
    md("""
# stochabs_nb design dashboard

Tune the precision ε, the sampling time τ, the state quantisation η and the input quantisation μ (plus q, the theorem,
the method for h(σ, τ) and the convention) and watch the moment bound, the ε lower bounds of both theorems, the
conditions, the largest admissible η, the abstraction's size and the guarantees of the inflated formula follow.
**Build and synthesise** builds the abstraction, synthesises the specification and simulates the closed loop.

This notebook is also a Voilà app: `voila notebooks/00_dashboard.ipynb`.
"""),
    code("""
from stochabs_nb.widgets import dashboard

dash = dashboard(case="dc-motor", inflation=3.0)
dash
"""),
]

# ---------------------------------------------------------------------------------------------------- 01
NOTEBOOKS["01_quickstart"] = [
    md("""
# Quick start

From a stochastic system to a controller with probabilistic guarantees in five calls:

1. `certify(system, q)` — a δ-ISS-M_q Lyapunov function (LMI, Corollary `corollary`);
2. `design(system, cert, tau, epsilon, ...)` (from `stochabs_nb.bisimulation`; also `stochabs_nb.design`) — the admissible quantisation (Theorems `main_theorem` / `main_theorem2`);
3. `abstract(system, tau, eta, mu)` — the finite symbolic model S_q(Σ);
4. `synthesize(model, spec, labels)` — a controller for an LTL formula;
5. `simulate(system, controller, x0, ...)` — the closed loop on the SDE.

Every number is computed in the **sound** convention (what the proofs support) unless `convention="paper"` asks for the
formulas as printed (NOTES E1–E8). The example is the paper's noisy DC motor (eq `DCmotor`).
"""),
    SETUP,
    code("""
case = cases.dc_motor()
system = case.system
# finite_inputs=True: the controller uses only U_q = [U]_mu (Remark remark5, as the case study and the paper); the
# claims then cover those inputs only (the default for a box U is every input of U, with mu > 0 in the conditions)
cert = sab.certify(system, q=1, finite_inputs=True)                                   # the toolkit's own P
cert_paper = sab.certify(system, q=1, P=case.params["P"], kappa_hat=40.0, finite_inputs=True)  # printed P, kappa_hat = 40
print(cert.summary())
"""),
    md("""
## The paper's design, both conventions

The paper takes τ = 0.01, ε = 1, η = 0.01, μ = 0.1 (11 inputs). In the paper convention h(σ, τ) of Corollary
`corollary1` is plugged in as a first moment and η = 0.01 is admissible; soundly (NOTES E2) the same h needs √h = 0.128
and ε = 1 is *not* certified at τ = 0.01 — but the exact moment bound (NOTES §3) certifies it, with η up to 0.049 (nearest successors: transition radius η/2, docs/sound_theorems.md).
"""),
    code("""
rows = [("paper, printed P, corollary1", cert_paper, "paper", "corollary1"),
        ("sound, printed P, corollary1", cert_paper, "sound", "corollary1"),
        ("sound, printed P, exact_linear", cert_paper, "sound", "exact_linear"),
        ("sound, own P, exact_linear", cert, "sound", "exact_linear")]
for label, c, conv, hm in rows:
    d = design(system, c, tau=0.01, epsilon=1.0, mu=0.1, theorem="lyapunov", convention=conv, h_method=hm, eta=0.01)
    print(f"{label:32s} h = {d.h:.6f}  eps > {d.eps_lower_bound:.4f}  eta_max = {max(d.eta_max, 0):.5f}  "
          f"eta = 0.01 feasible: {d.feasible!s:5s} |X_q| = {d.n_states}  |U_q| = {d.n_inputs}")
""", check=True),
    md("""
## Tune it live

Move ε, τ, η, μ: the read-outs follow at once (the certificate is computed once). **Build and synthesise** builds the
abstraction for the current setting, synthesises ◇□W ∧ □Z and simulates the closed loop.
"""),
    code("""
from stochabs_nb.widgets import dashboard
dash = dashboard(case=case, cert=cert)
dash
"""),
    md("""
## The same in code, at a coarse setting

ε = 1.2 and τ = 0.02 admit a coarse grid (43² states), so this runs in seconds.
"""),
    code("""
d = design(system, cert, tau=0.02, epsilon=1.2, mu=0.1, theorem="lyapunov")
print(d.message)
model = sab.abstract(system, d.tau, d.eta, mu=0.1)
ctrl = sab.synthesize(model, case.spec, case.labels)
print(f"|X_q| = {model.n_states}, |U_q| = {model.n_inputs}, winning initial states: {int(ctrl.initial_winning.sum())}, "
      f"x0 = {case.x0} winning: {ctrl.is_winning(case.x0)}")
""", check=True),
    code("""
sim = sab.simulate(system, ctrl, case.x0, n_paths=20, horizon=100, seed=1)
from IPython.display import Image
from stochabs_nb.widgets import BuildResult, figure_build
res = BuildResult(model, ctrl, sim, int(ctrl.initial_winning.sum()), ctrl.is_winning(case.x0))
Image(figure_build(res, case.labels))
"""),
]

# ---------------------------------------------------------------------------------------------------- 02
NOTEBOOKS["02_dc_motor"] = [
    md("""
# DC motor, end to end (eq `DCmotor`, q = 1)

The paper's second case study: a noisy DC motor, τ = 0.01, ε = 1, η = 0.01, [U]_0.1 (11 inputs), specification
◇□W ∧ □Z ("reach and stay while staying"). Every published number next to the paper-convention and the sound
reproductions, then the abstraction at the paper's grid (1 002 001 states), the synthesis, the closed loop and the
guarantees.
"""),
    SETUP,
    code("""
from stochabs_nb.reproduction import reproduce
from stochabs_nb import guarantees as G
case = cases.dc_motor()
system = case.system
print(reproduce("dc-motor").format())
"""),
    code("""
# finite_inputs=True: the controller uses only U_q = [U]_0.1 (Remark remark5, as the case study and the paper)
cert_paper = sab.certify(system, 1, P=case.params["P"], kappa_hat=40.0, finite_inputs=True)
cert = sab.certify(system, 1, finite_inputs=True)
d_paper = design(system, cert_paper, 0.01, 1.0, mu=0.1, convention="paper", eta=0.01)
d_sound = design(system, cert, 0.01, 1.0, mu=0.1, convention="sound", eta=0.01)
for d in (d_paper, d_sound):
    print(f"{d.convention:5s}: h = {d.h:.6f} ({d.h_method}), eps > {d.eps_lower_bound:.4f}, eta_max = {d.eta_max:.5f}, "
          f"eta = {d.eta} feasible = {d.feasible}, |X_q| = {d.n_states}, |U_q| = {d.n_inputs}, "
          f"memory = {d.memory_bytes / 2**20:.1f} MiB")
tau_min = np.log(cert_paper.constants("paper").beta_coef) / cert_paper.constants("paper").kappa
print(f"Theorem main_theorem2 needs tau > {tau_min:.5f} (paper: 'tau < 0.026')")
""", check=True),
    md("""
## The abstraction at the paper's grid and the synthesis

η = 0.01 on D = [−5, 5]²: 1001² = 1 002 001 states × 11 inputs (sound: admissible with the exact moment bound).
"""),
    code("""
import time
t0 = time.perf_counter()
model = sab.abstract(system, 0.01, 0.01, mu=0.1, progress=False)
t1 = time.perf_counter()
ctrl = sab.synthesize(model, case.spec, case.labels)
t2 = time.perf_counter()
print(f"abstraction {t1 - t0:.1f} s (paper, Pessoa: 148 s), synthesis {t2 - t1:.1f} s (paper: 3.88 s)")
"""),
    code("""
win = ctrl.initial_winning
print(f"|X_q| = {model.n_states}, |U_q| = {model.n_inputs}, automaton states = {ctrl.n_aut}")
print(f"winning initial states: {int(win.sum())} ({100 * win.mean():.2f} %), x0 = {case.x0} winning: {ctrl.is_winning(case.x0)}")
""", check=True),
    code("""
sim = sab.simulate(system, ctrl, case.x0, n_paths=200, horizon=100, seed=2024)
from IPython.display import Image
from stochabs_nb.widgets import BuildResult, figure_build
Image(figure_build(BuildResult(model, ctrl, sim, int(win.sum()), True), case.labels))
"""),
    md("""
## Guarantees of the inflated formula, against Monte Carlo

Theorem `lemma6` (finite horizon {0, 0.01, …, 1}): the paper reports φ¹ with probability ≥ 70 %; eq `simultaneous1`
gives 68.7 % with its numbers (paper convention), and the sound value with the toolkit's certificate (q = 2 form of the
same P, NOTES E7). The Monte Carlo estimate (Clopper–Pearson 95 %) must not fall below the bound.
"""),
    code("""
bound = {}
for conv in ("paper", "sound"):
    for row in G.case_rows(case, conv):
        v = row["computed"]
        print(f"{conv:5s} {row['quantity'][:62]:62s} published {row['published']!s:6s} -> "
              f"{v if not isinstance(v, float) else round(v, 4)}")
        if row["quantity"].startswith("P[phi^1] over") and "computed" not in row["quantity"]:
            bound[conv] = v
""", check=True),
    code("""
chk = G.empirical_check(sim, case.spec, case.labels, 1.0, bound["sound"])
print(chk["report"])
"""),
]

# ---------------------------------------------------------------------------------------------------- 03
NOTEBOOKS["03_pendulum"] = [
    md("""
# Pendulum, end to end (eq `example`, q = 2)

The paper's first case study: a noisy pendulum, τ = 3, ε = 0.085, [U]_0.5 (7 inputs), specification
◇□W₁ ∧ ◇(W₁ ∧ ◇W₂) ("sequential target tracking"). The printed certificate does not hold (NOTES E5, notebook 04): the
paper convention reproduces the published numbers with the published κ and ρ taken as given; the sound convention uses
the toolkit's own certificate and the certificate-based moment bound.
"""),
    SETUP,
    code("""
from stochabs_nb.reproduction import reproduce
from stochabs_nb import guarantees as G
case = cases.pendulum()
system = case.system
print(reproduce("pendulum").format())
"""),
    code("""
# finite_inputs=True: the controller uses only U_q = [U]_0.5 (Remark remark5, as the case study and the paper)
cert_paper = sab.certify(system, 2, P=case.params["P"], kappa=case.params["kappa"], rho=case.params["rho_coef"],
                         V_scale="unscaled", finite_inputs=True)
cert = sab.certify(system, 2, finite_inputs=True)
d_paper = design(system, cert_paper, 3.0, 0.085, mu=0.5, theorem="beta", convention="paper", h_method="corollary1",
                     norm="2")
print(f"paper: h = {d_paper.h:.4e} (corollary1, 2-norms), eps > {d_paper.eps_lower_bound:.4f} (main_theorem2), "
      f"eta_max = {d_paper.eta_max:.6f}, |X_q| = {d_paper.n_states}, |U_q| = {d_paper.n_inputs}")
lb_lyap = design(system, cert_paper, 3.0, 0.085, mu=0.5, theorem="lyapunov", convention="paper",
                     h_method="corollary1", norm="2").eps_lower_bound
print(f"paper: eps > {lb_lyap:.4f} (main_theorem, eq lower_bound)")
# sound convention: Theorem main_theorem is refused for q = 2 (docs/sound_theorems.md); main_theorem2 ("beta"),
# the P-weighted L2 rule ("weighted") and "auto" (the rule with the largest eta) apply
for eps in (0.085, 0.1):
    for th in ("beta", "weighted", "auto"):
        d = design(system, cert, 3.0, eps, mu=0.5, theorem=th)
        print(f"sound, own P: eps = {eps}, {th:8s} -> {d.theorem:8s}: h = {d.h:.4e} ({d.h_method}), "
              f"eps > {d.eps_lower_bound:.4f}, feasible = {d.feasible}, eta_max = {d.eta_max:.6f}, |X_q| = {d.n_states}")
""", check=True),
    md("""
The same in the dashboard: the printed certificate, the paper convention, Corollary `corollary1` with 2-norms and
Theorem `main_theorem2` (switch the convention to *sound* to see the printed P refused, or the certificate to the
toolkit's own).
"""),
    code("""
from stochabs_nb.widgets import dashboard
dashboard(case=case, certificate="printed", convention="paper", h_method="corollary1", norm="2", theorem="beta")
"""),
    md("""
## The abstraction at the paper's grid, the synthesis and the closed loop

η = 0.003288 (paper convention, ε = 0.085): 609² = 370 881 states × 7 inputs; each transition integrates the nonlinear
noise-free pendulum over τ = 3.
"""),
    code("""
import time
t0 = time.perf_counter()
model = sab.abstract(system, 3.0, d_paper.eta, mu=0.5, progress=False)
t1 = time.perf_counter()
ctrl = sab.synthesize(model, case.spec, case.labels)
t2 = time.perf_counter()
print(f"abstraction {t1 - t0:.1f} s (paper, Pessoa: 17278 s), synthesis {t2 - t1:.1f} s (paper: 3.02 s)")
"""),
    code("""
win = ctrl.initial_winning
print(f"|X_q| = {model.n_states}, |U_q| = {model.n_inputs}, automaton states = {ctrl.n_aut}")
print(f"winning initial states: {int(win.sum())} ({100 * win.mean():.2f} %), x0 = {case.x0} winning: {ctrl.is_winning(case.x0)}")
""", check=True),
    code("""
sim = sab.simulate(system, ctrl, case.x0, n_paths=200, horizon=9, seed=7)
from IPython.display import Image
from stochabs_nb.widgets import BuildResult, figure_build
Image(figure_build(BuildResult(model, ctrl, sim, int(win.sum()), ctrl.is_winning(case.x0)), case.labels))
"""),
    md("""
## Guarantees

Theorem `lemma2`: ◇W₁^{0.28} with probability ≥ 1 − 0.085/0.28 = 69.6 % (paper: 70 %). Theorem `lemma6`: φ^{0.31} over
{0, 3, …, 27} with ≥ 67.9 % by eq `simultaneous1` (paper: 70 %, rounded up).
"""),
    code("""
print(f"lemma2 (paper): P >= {100 * G.lemma2_probability(0.085, 0.28, convention='paper'):.1f} %")
r6 = G.lemma6_from_objects(system, cert_paper, d_paper, 0.31, 9, convention="paper")
print(f"lemma6 (paper): alpha = {r6['alpha'].value:.5f}, precision = {r6['precision']:.5f}, P >= {100 * r6['bound'].probability:.1f} %")
print(r6["statement"])
""", check=True),
    code("""
chk = G.empirical_check(sim, case.spec, case.labels, 0.31, r6["bound"].probability)
print(chk["report"])
"""),
]

# ---------------------------------------------------------------------------------------------------- 05
NOTEBOOKS["05_ltl_synthesis"] = [
    md("""
# LTL synthesis with your own formula

`synthesize(model, spec, labels)` takes any LTL formula in Spot's syntax over the names of `labels` (boxes or unions of
boxes). Here, on the DC motor abstraction of a sound design: patrol two targets forever while staying in a corridor and
avoiding an obstacle, compared with simpler formulas on the same model.
"""),
    SETUP,
    code("""
from stochabs_nb import Box
from stochabs_nb.synthesis import SpecError
case = cases.dc_motor()
system = case.system
cert = sab.certify(system, 1, finite_inputs=True)   # the controller uses only U_q = [U]_0.1 (Remark remark5)
d = design(system, cert, tau=0.02, epsilon=1.0, mu=0.1)   # eta must stay below the thinnest label (0.3)
model = sab.abstract(system, d.tau, d.eta, mu=0.1)
print(f"eta = {d.eta:.5f}, |X_q| = {model.n_states}, |U_q| = {model.n_inputs}")
""", check=True),
    code("""
labels = {
    "A": Box([3.5, -0.3], [4.5, 0.3]),       # target A (high speed)
    "B": Box([-4.5, -0.3], [-3.5, 0.3]),     # target B (reverse)
    "Z": Box([-5.0, -0.4], [5.0, 0.4]),      # corridor in current
    "O": Box([-0.5, -0.4], [0.5, -0.1]),     # an obstacle
}
formulas = {
    "reach A": "F A",
    "reach and stay in A, inside Z": "F G A & G Z",
    "visit A then B, avoid O": "F (A & F B) & G !O",
    "patrol A and B forever, in Z, avoid O": "G F A & G F B & G Z & G !O",
}
controllers = {}
for name, f in formulas.items():
    ctrl = sab.synthesize(model, f, {k: v for k, v in labels.items() if k in f})
    controllers[name] = ctrl
    print(f"{name:40s} {f:30s} automaton states {ctrl.n_aut:2d}, winning initial states {int(ctrl.initial_winning.sum())}")
""", check=True),
    code("""
try:
    sab.synthesize(model, "F A & G", labels)
except SpecError as exc:
    print("bad formula ->", str(exc).splitlines()[0])
""", check=True),
    code("""
ctrl = controllers["patrol A and B forever, in Z, avoid O"]
x0 = np.array([0.0, 0.0])
print("x0 winning:", ctrl.is_winning(x0))
sim = sab.simulate(system, ctrl, x0, n_paths=10, horizon=300, seed=5)
from IPython.display import Image
from stochabs_nb.widgets import BuildResult, figure_build
Image(figure_build(BuildResult(model, ctrl, sim, int(ctrl.initial_winning.sum()), ctrl.is_winning(x0)), labels))
"""),
]

# ---------------------------------------------------------------------------------------------------- 06
NOTEBOOKS["06_guarantees_vs_monte_carlo"] = [
    md("""
# Guarantees against Monte Carlo

The theorems give *lower bounds* on the probability that the closed loop stays close to the abstract run (and so
satisfies the inflated formula φ^r): Theorem `lemma2` (pointwise in time, Markov) and Theorem `lemma6` (finite horizon,
Kushner's inequality, eq `simultaneous1`/`simultaneous2`). Monte Carlo on the SDE (seeded; Clopper–Pearson 95 %
intervals) shows how conservative they are — and must never fall clearly below them.

The DC motor at the paper's setting (τ = 0.01, η = 0.01, 1 002 001 states), sound convention: the precision of the
abstraction against the noise-free system from eqs `bisim_cond10`/`bisim_cond0` (dual-norm γ̂, NOTES E3), α of
Theorem `lemma6` for the q = 2 form of the certificate's P over Z (NOTES E7).
"""),
    SETUP,
    code("""
from stochabs_nb import guarantees as G
case = cases.dc_motor()
system, Z = case.system, case.labels["Z"]
cert = sab.certify(system, 1, finite_inputs=True)   # the controller uses only U_q = [U]_0.1 (Remark remark5)
d = design(system, cert, 0.01, 1.0, mu=0.1, eta=0.01)
model = sab.abstract(system, d.tau, d.eta, mu=0.1, progress=False)
ctrl = sab.synthesize(model, case.spec, case.labels)
print(d.message)
print(f"winning initial states {int(ctrl.initial_winning.sum())}, x0 winning {ctrl.is_winning(case.x0)}")
""", check=True),
    code("""
k = cert.constants("sound")
prec = G.precision_bisim_cond0(d.eta, k.gamma_hat, k.alpha_lo, k.alpha_hi, k.kappa, d.tau)
alpha = G.lemma6_alpha(system.sigmas, cert.P, Z, 2, "lemma", "sound")
alpha_lo2, kappa2 = float(np.linalg.eigvalsh(cert.P)[0]) / 2, cert.kappa_hat   # q = 2 form of the same P
N = 100

def lemma6(r):
    try:
        return G.lemma6_probability_for_inflation(r, prec, alpha.value, kappa2, alpha_lo2, 2, N, d.tau).probability
    except ValueError:
        return float("nan")

def lemma2(r):
    return G.lemma2_probability(d.epsilon, r, q=d.q) if r >= d.epsilon else float("nan")

def pct(p):
    return "  n/a" if not np.isfinite(p) else f"{100 * p:5.1f}"

print(f"precision of S_q vs the noise-free system: {prec:.4f}; alpha = {alpha.value:.4f} ({alpha.note})")
radii = [0.25, 0.5, 1.0, 1.5, 2.0]
for r in radii:
    print(f"r = {r:4.2f}: lemma2 (eps = {d.epsilon:g}) >= {pct(lemma2(r))} %   lemma6 (N = {N}) >= {pct(lemma6(r))} %")
""", check=True),
    code("""
sim = sab.simulate(system, ctrl, case.x0, n_paths=1000, horizon=N, seed=123)
for r in radii:
    print(f"r = {r:4.2f}: Monte Carlo P[sup_k |xi(k tau) - X(k)| <= r] = {G.empirical_tube(sim, r)}   lemma6 bound {pct(lemma6(r))} %")
"""),
    code("""
import matplotlib.pyplot as plt
rr = np.linspace(0.1, 2.5, 49)
fig, ax = plt.subplots(figsize=(6, 3.5))
ax.plot(rr, [G.empirical_tube(sim, r).p_hat for r in rr], "k-", label="Monte Carlo (1000 paths)")
ax.plot(rr, [lemma6(r) for r in rr], label="Theorem lemma6 (whole horizon)")
ax.plot(rr, [lemma2(r) for r in rr], label="Theorem lemma2 (pointwise)")
ax.set_xlabel("inflation radius r"); ax.set_ylabel("probability"); ax.set_ylim(0, 1.02); ax.legend(); ax.grid(alpha=.3)
"""),
    code("""
ok = all(G.empirical_tube(sim, r).hi >= np.nan_to_num(lemma6(r)) for r in radii)
print("Monte Carlo consistent with every lemma6 bound:", ok)
chk = G.empirical_check(sim, case.spec, case.labels, 1.0, lemma6(1.0))
print("formula check consistent:", chk["consistent"])
""", check=True),
]

# ---------------------------------------------------------------------------------------------------- 07
NOTEBOOKS["07_your_own_system"] = [
    md("""
# Template: your own system

Replace the matrices (or the drift function) below with your model and run top to bottom. A linear SDE
dξ = (Aξ + Bu)dt + Σᵢ σᵢ ξ dWⁱ on a box D with inputs in a box U; for a nonlinear drift use
`NonlinearSystem(f, n, m, U, D, sigmas=[...], jacobian=..., jacobian_bounds=(J_lo, J_hi))`.
"""),
    SETUP,
    code("""
from stochabs_nb import LinearSystem, NonlinearSystem, Box

# --- your model -------------------------------------------------------------------------------
A = np.array([[-1.0, 0.5], [-0.5, -2.0]])
B = np.array([[0.0], [1.0]])
sigmas = [0.1 * np.eye(2)]                    # sigma(x) = [sigma_1 x]
D = Box([-2.0, -2.0], [2.0, 2.0])
U = Box([-1.0], [1.0])
system = LinearSystem(A, B, sigmas, U=U, D=D, name="my system")
spec = "F G T & G !O"                         # reach and stay in T, never enter O
labels = {"T": Box([0.0, 0.1], [0.4, 0.7]), "O": Box([-1.0, -0.2], [-0.7, 0.2])}  # target, obstacle
x0 = np.array([-1.5, 0.0])
# ----------------------------------------------------------------------------------------------
"""),
    code("""
# optimize="epsilon": among the certificates, keep the P with the smallest epsilon lower bound at tau
# (maximising kappa_hat alone can return a badly conditioned P, NOTES section 3)
# finite_inputs=True: the refined controller only uses inputs of U_q = [U]_mu (Remark remark5); the designs' claims
# then cover those inputs only (leave it out for claims over every input of the box U: mu > 0 in the conditions)
cert = sab.certify(system, q=2, optimize="epsilon", tau=1.0, finite_inputs=True)
print(cert.summary())
""", check=True),
    code("""
# q = 2, sound convention: Theorem main_theorem ("lyapunov") is refused (docs/sound_theorems.md); the P-weighted
# L2 rule ("weighted") needs finite inputs (the certificate's finite_inputs=True); "auto" takes the largest eta
for tau in (0.5, 1.0, 2.0):
    for th in ("beta", "weighted", "auto"):
        try:
            d = design(system, cert, tau=tau, epsilon=0.3, mu=0.25, theorem=th)
        except ValueError as exc:
            print(f"tau = {tau}: {th:8s} refused: {str(exc).split(':')[0]}")
            continue
        print(f"tau = {tau}: {th:8s} eps > {d.eps_lower_bound:.4f}, feasible {d.feasible!s:5s}, eta_max = {max(d.eta_max, 0):.4f}, "
              f"|X_q| = {d.n_states}")
""", check=True),
    code("""
from stochabs_nb.widgets import dashboard
dashboard(system, cert, spec=spec, labels=labels, x0=x0, tau=1.0, epsilon=0.3, mu=0.25)
"""),
    code("""
d = design(system, cert, tau=1.0, epsilon=0.3, mu=0.25, theorem="auto")
print(d.message)
model = sab.abstract(system, d.tau, d.eta, mu=0.25)
ctrl = sab.synthesize(model, spec, labels)
print(f"|X_q| = {model.n_states}, |U_q| = {model.n_inputs}, winning initial states {int(ctrl.initial_winning.sum())}, "
      f"x0 winning {ctrl.is_winning(x0)}")
""", check=True),
    code("""
sim = sab.simulate(system, ctrl, x0, n_paths=20, horizon=20, seed=0)
from IPython.display import Image
from stochabs_nb.widgets import BuildResult, figure_build
Image(figure_build(BuildResult(model, ctrl, sim, int(ctrl.initial_winning.sum()), ctrl.is_winning(x0)), labels))
"""),
]

# ---------------------------------------------------------------------------------------------------- 04
NOTEBOOKS["04_certificates"] = [
    md("""
# Certificates: the LMI, the pendulum's failing printed P, and the toolkit's own

A quadratic δ-ISS-M_q Lyapunov function V(x, x') = c((x − x')ᵀP(x − x'))^{q/2} (eq `V`) certifies the system when
* linear systems: the LMI `LMI` **PA + AᵀP + ΣσᵢᵀPσᵢ ≼ −κ̂P** holds (Corollary `corollary`);
* nonlinear systems with linear diffusion: the contraction inequality (Remark after Corollary `corollary`) holds at every
  vertex of an interval enclosure of the Jacobian over D (the inequality is affine in the Jacobian).

`certify(system, q, P=...)` verifies a given P (largest κ̂ for it, by a generalised eigenvalue problem);
`certify(system, q)` searches for one (bisection over an SDP with cvxpy/Clarabel).
"""),
    SETUP,
    code("""
from stochabs_nb.certificates import certify
from stochabs_nb.bounds import moment_bound

motor, pend = cases.dc_motor(), cases.pendulum()
"""),
    md("""
## DC motor: the printed P and κ̂ = 40

The paper prints P = [[1.2201, 0.2224], [0.2224, 1.2248]] with κ̂ = 40. The LMI with these numbers fails by about
2·10⁻³ (P is rounded); the best rate for that P is 39.998, and the best over all P is about 41.3 (NOTES §2).
"""),
    code("""
# finite_inputs=True: the case studies' controllers use only U_q (Remark remark5); it fixes which constants apply
cert_motor_paper = certify(motor.system, 1, P=motor.params["P"], kappa_hat=40.0, finite_inputs=True)
S = np.einsum("pki,kl,plj->ij", motor.system.sigmas, cert_motor_paper.P, motor.system.sigmas)
A, P = motor.system.A, cert_motor_paper.P
lmi_at_40 = P @ A + A.T @ P + S + 40.0 * P
print(f"largest eigenvalue of PA + A'P + S + 40 P: {np.linalg.eigvalsh(lmi_at_40).max():+.2e}  (> 0: LMI fails)")
print(f"best kappa_hat for the printed P: {cert_motor_paper.kappa_hat:.3f}")
""", check=True),
    code("""
cert_motor = certify(motor.system, 1, finite_inputs=True)
print(f"toolkit's own P (lambda_min normalised to 1):\\n{np.round(cert_motor.P, 4)}")
print(f"kappa_hat = {cert_motor.kappa_hat:.2f}, cond(P) = {cert_motor.condition_number:.3f}, valid = {cert_motor.valid}")
print(f"sampled check of condition (iii): passed = {cert_motor.sampled_check['passed']}")
""", check=True),
    md("""
The constants of Definition `delta_PISS_Lya` in both conventions (paper: as printed; sound: with NOTES E1/E3 —
γ̂ with the dual norm, γ = ρ/(κ α) without the 1/e):
"""),
    code("""
def constants_table(cert, label):
    for conv in ("paper", "sound"):
        k = cert.constants(conv)
        print(f"{label:24s} {conv:5s}: alpha_lo = {k.alpha_lo:.5f}, alpha_hi = {k.alpha_hi:.5f}, kappa = {k.kappa:.4f}, "
              f"gamma_hat = {k.gamma_hat:.5f}, beta = {k.beta_coef:.4f} r e^(-kappa s)")

constants_table(cert_motor_paper, "DC motor, printed P")
constants_table(cert_motor, "DC motor, toolkit P")
""", check=True),
    md("""
## Pendulum: the printed P does not certify anything

The pendulum study states P = [[1.5, 0.3], [0.3, 1.5]], κ = 0.7691 and ρ(r) = 8.76 r. Over the Jacobian enclosure
(cos ξ₁ ∈ [cos 1, 1] on D) the contraction inequality has best rate κ̂ = −15.28 for that P: it **fails**
(NOTES E5). A concrete violating pair: x = (0.1, −0.104), x′ = 0, u = u′ gives L V = +0.381 > 0.
"""),
    code("""
cert_pend_paper = certify(pend.system, 2, P=pend.params["P"], kappa=pend.params["kappa"],
                          rho=pend.params["rho_coef"], V_scale="unscaled", finite_inputs=True)
print(f"best kappa_hat for the printed P: {cert_pend_paper.kappa_hat:.2f}  valid = {cert_pend_paper.valid}")
print(f"sampled check: passed = {cert_pend_paper.sampled_check['passed']}")
""", check=True),
    code("""
from stochabs_nb.certificates import generator_V
x, xp, u = np.array([0.1, -0.104]), np.zeros(2), np.zeros(1)
LV = generator_V(pend.system, pend.params["P"], 2, 1.0, x, xp, u, u)
print(f"L V at x = (0.1, -0.104), x' = 0, u = u': {LV[0]:+.3f}  (> 0: V is not a Lyapunov function)")
""", check=True),
    md("""
The sound convention refuses to use a failing certificate; the paper convention reproduces the published numbers with
the published κ and ρ taken as given:
"""),
    code("""
try:
    cert_pend_paper.constants("sound")
    moment_bound(pend.system, cert_pend_paper, 3.0, convention="sound")
except ValueError as exc:
    print("sound convention:", str(exc)[:160], "...")
k = cert_pend_paper.constants("paper")
print(f"paper convention: alpha_lo = {k.alpha_lo:.2f}, alpha_hi = {k.alpha_hi:.2f}, kappa = {k.kappa:.4f}, "
      f"gamma_hat = {k.gamma_hat:.2f}, beta = {k.beta_coef:.2f} r e^(-kappa s)")
""", check=True),
    code("""
cert_pend = certify(pend.system, 2, finite_inputs=True)
print(f"toolkit's own P:\\n{np.round(cert_pend.P, 4)}")
print(f"kappa_hat = {cert_pend.kappa_hat:.3f}, valid = {cert_pend.valid}, rigorous enclosure = {cert_pend.rigorous_enclosure}")
constants_table(cert_pend, "pendulum, toolkit P")
""", check=True),
    md("""
## The moment bound h(σ, τ) from each certificate

h bounds E‖ξ(τ) − ξ̄(τ)‖² (second moment, NOTES E2). Paper: Corollary `corollary1` (DC motor, ∞-norms; pendulum
linearised at 0 with 2-norms, which is how 1.2437·10⁻³ arises); sound: the exact moment ODEs for the linear motor,
the certificate-based contraction bound for the nonlinear pendulum (NOTES §3).
"""),
    code("""
rows = [
    ("DC motor  paper corollary1 (inf)", moment_bound(motor.system, cert_motor_paper, 0.01, "corollary1", "paper")),
    ("DC motor  sound corollary1", moment_bound(motor.system, cert_motor, 0.01, "corollary1", "sound")),
    ("DC motor  sound exact_linear", moment_bound(motor.system, cert_motor, 0.01, "exact_linear", "sound")),
    ("pendulum  paper corollary1 (2-norm)", moment_bound(pend.system, cert_pend_paper, 3.0, "corollary1", "paper", norm="2")),
    ("pendulum  paper corollary1 (inf)", moment_bound(pend.system, cert_pend_paper, 3.0, "corollary1", "paper")),
    ("pendulum  sound contraction (box U)", moment_bound(pend.system, cert_pend, 3.0, "contraction", "sound")),
    # the case's inputs U_q = [U]_0.5 (Remark remark5): each input contracts towards its own equilibrium
    ("pendulum  sound contraction (U_q)", moment_bound(pend.system, cert_pend, 3.0, "contraction", "sound",
                                                       inputs=pend.system.input_grid(0.5))),
]
for label, h in rows:
    print(f"{label:38s} h = {h.value:.5g}   (eq {h.equation})")
""", check=True),
]

NB_ORDER = list(NOTEBOOKS)


def build(name: str, cells: list) -> nbformat.NotebookNode:
    nb = new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.metadata["language_info"] = {"name": "python"}
    for i, (kind, src) in enumerate(cells):
        cell = new_markdown_cell(src) if kind == "md" else new_code_cell(src)
        cell["id"] = f"{name[:2]}-{i:02d}"  # stable ids: regenerating a notebook changes only what changed
        nb.cells.append(cell)
    return nb


def _use_working_tree() -> None:
    """Kernels import the package from this checkout (not a possibly older installed copy)."""
    import os

    root = str(HERE.parent)
    parts = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    if root not in parts:
        os.environ["PYTHONPATH"] = os.pathsep.join([root] + parts)


def execute(nb: nbformat.NotebookNode, timeout: int = 1800) -> float:
    from nbclient import NotebookClient

    _use_working_tree()

    t = time.perf_counter()
    NotebookClient(nb, timeout=timeout, kernel_name="python3", resources={"metadata": {"path": str(HERE)}}).execute()
    return time.perf_counter() - t


def errors(nb) -> list:
    return [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.get("output_type") == "error"]


def main(argv: list[str]) -> int:
    run = "--no-exec" not in argv
    wanted = [a for a in argv if not a.startswith("--")]
    status = 0
    for name, cells in sorted(NOTEBOOKS.items()):
        if wanted and not any(name.startswith(w) for w in wanted):
            continue
        nb = build(name, cells)
        path = HERE / f"{name}.ipynb"
        if run:
            try:
                dt = execute(nb)
            except Exception as exc:  # noqa: BLE001 - report and go on with the next notebook
                import re
                import tempfile

                dbg = Path(tempfile.gettempdir()) / f"{name}.failed.ipynb"
                nbformat.write(nb, dbg)
                msg = re.sub(r"\x1b\[[0-9;]*m", "", str(exc))
                print(f"{name}: FAILED, partial run in {dbg}: {type(exc).__name__}: {msg[-1200:]}", flush=True)
                status = 1
                continue
            if errors(nb):
                print(f"{name}: error outputs, not saved", flush=True)
                status = 1
                continue
            print(f"{name}: executed in {dt:.1f} s", flush=True)
        for c in nb.cells:  # execution metadata holds timestamps: keep the stored files stable
            c.get("metadata", {}).pop("execution", None)
        nbformat.write(nb, path)
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
