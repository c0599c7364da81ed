"""Layer 3: analysis — delta-ISS-M_q certificates (:mod:`.certificates`), moment bounds (:mod:`.bounds`) and the
choice of (epsilon, tau, eta, mu) by the theorems (:mod:`.design`)."""
