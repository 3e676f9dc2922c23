"""``import ipmd`` stays light: sympy, matplotlib and nbclient load on first use only."""

import subprocess
import sys

HEAVY = ("sympy", "matplotlib", "nbclient", "jupytext")


def _modules_after(code: str) -> set[str]:
    done = subprocess.run([sys.executable, "-c", code + "\nimport sys\nprint(' '.join(sys.modules))"],
                          capture_output=True, text=True, check=True)
    return set(done.stdout.split())


def test_import_ipmd_loads_no_heavy_module():
    loaded = _modules_after("import ipmd")
    assert not {name for name in loaded if name.split(".")[0] in HEAVY}


def test_import_ipmd_loads_no_numerical_library_until_a_name_is_used():
    """As the README says: ``import ipmd`` loads none of numpy, scipy, pandas; ``ipmd.ipmd`` does."""
    numerical = {"numpy", "scipy", "pandas"}
    assert not numerical & {name.split(".")[0] for name in _modules_after("import ipmd")}
    assert numerical <= {name.split(".")[0] for name in _modules_after("import ipmd; ipmd.ipmd")}


def test_the_subprocess_check_as_a_one_liner():
    code = ("import ipmd, sys; "
            "assert 'sympy' not in sys.modules and 'matplotlib' not in sys.modules and 'nbclient' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_importing_bounds_does_not_build_the_expressions():
    loaded = _modules_after("import ipmd.bounds, ipmd.theory")
    assert "sympy" not in loaded


def test_the_public_api_still_reaches_sympy_on_first_use():
    code = """
import ipmd
from ipmd import bounds, theory
import ipmd.bounds as again
assert again is bounds is ipmd.bounds and theory is ipmd.theory
import math
by_hand = (24 * 2**0.5 + 36 * (56 + math.log(600))) / (2e-6 * 600**0.5)  # Eq. (3.2), gap0 = D0 = 0
assert math.isclose(ipmd.bounds.theorem_3_6(6, 6, 0.99, 600, 0.0, 0.0), by_hand, rel_tol=1e-12)
import sympy
assert isinstance(bounds.THEOREM_3_6, sympy.Expr) and bounds.N in bounds.THEOREM_3_6.free_symbols
assert set(bounds.FORMS) == {"theorem_3_6", "proof_final", "corrected", "repaired"}
from ipmd.bounds import REPAIRED, tau, chain_from_3_7
assert tau in REPAIRED.free_symbols and chain_from_3_7().equals(bounds.PROOF_FINAL)
assert {"bounds", "theory", "outputs", "notebooks"} <= set(dir(ipmd))
"""
    assert "sympy" in _modules_after(code)


def test_an_unknown_attribute_is_still_an_attribute_error():
    import pytest

    import ipmd
    from ipmd import bounds

    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = ipmd.nope
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = bounds.nope
