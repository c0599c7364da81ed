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

dash = dashboard(case="dc-motor")
dash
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
cert_motor_paper = certify(motor.system, 1, P=motor.params["P"], kappa_hat=40.0)
S = np.einsum("pki,kl,plj->ij", motor.system.sigmas, cert_motor_paper.P, motor.system.sigmas)
A, P = motor.system.A, cert_motor_paper.P
lmi_at_40 = P @ A + A.T @ P + S + 40.0 * P
print(f"largest eigenvalue of PA + A'P + S + 40 P: {np.linalg.eigvalsh(lmi_at_40).max():+.2e}  (> 0: LMI fails)")
print(f"best kappa_hat for the printed P: {cert_motor_paper.kappa_hat:.3f}")
""", check=True),
    code("""
cert_motor = certify(motor.system, 1)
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
                          rho=pend.params["rho_coef"], V_scale="unscaled")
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
cert_pend = certify(pend.system, 2)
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
    ("pendulum  sound contraction", moment_bound(pend.system, cert_pend, 3.0, "contraction", "sound")),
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
    for kind, src in cells:
        nb.cells.append(new_markdown_cell(src) if kind == "md" else new_code_cell(src))
    return nb


def execute(nb: nbformat.NotebookNode, timeout: int = 1800) -> float:
    from nbclient import NotebookClient

    t = time.perf_counter()
    NotebookClient(nb, timeout=timeout, kernel_name="python3", resources={"metadata": {"path": str(HERE)}}).execute()
    return time.perf_counter() - t


def errors(nb) -> list:
    return [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.get("output_type") == "error"]


def main(argv: list[str]) -> int:
    run = "--no-exec" not in argv
    wanted = [a for a in argv if not a.startswith("--")]
    status = 0
    for name, cells in NOTEBOOKS.items():
        if wanted and not any(name.startswith(w) for w in wanted):
            continue
        nb = build(name, cells)
        path = HERE / f"{name}.ipynb"
        if run:
            try:
                dt = execute(nb)
            except Exception as exc:  # noqa: BLE001 - report and go on with the next notebook
                print(f"{name}: FAILED ({type(exc).__name__}: {str(exc)[-1500:]})", flush=True)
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
