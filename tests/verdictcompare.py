"""The product (compiled kernels) against the readable oracle over one whole trace: identical
fault states and candidates in every period, reconstructed magnitudes equal to ``REL`` of their
scale.  Shared by tests/unit/test_fdi_compiled.py and tests/unit/test_mutation_kills.py."""

from __future__ import annotations

import numpy as np

from sbwsim.lockstep import Trace

#: Relative tolerance of the reconstructed magnitudes (issue 9: product = oracle to 1e-9).
REL = 1e-9


def assert_identical_verdicts(product: Trace, oracle: Trace) -> None:
    """Fail with the first differing period of a fault state, or the fault whose magnitude differs."""
    for name in product.states:
        changed = np.flatnonzero(product.states[name] != oracle.states[name])
        assert changed.size == 0, (name, "first differing period", int(changed[0]) if changed.size else None)
        a, b = product.reconstructed[name], oracle.reconstructed[name]
        scale = max(float(np.max(np.abs(b))), 1e-300)
        assert float(np.max(np.abs(a - b))) <= REL * scale, name
    assert product.candidates == oracle.candidates
