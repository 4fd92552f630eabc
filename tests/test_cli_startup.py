"""Start-up of the command line: what small commands import, and the lumped code cache.

Timings are measured by benchmarks/bench_cli.py (never asserted here); these tests pin
the causes: which heavy libraries a command loads, and that `lumped` is not derived
with SymPy on every run.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

HEAVY = ("numpy", "scipy", "sympy", "control", "matplotlib", "pandas", "rich")


def _loaded_after(argv: list[str]) -> tuple[int, list[str]]:
    code = (
        "import sys, io, contextlib\n"
        "from flexlink.cli import main\n"
        "out = io.StringIO()\n"
        "with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):\n"
        "    try:\n"
        f"        rc = main({argv!r})\n"
        "    except SystemExit as exc:\n"
        "        rc = exc.code\n"
        f"print(rc, [m for m in {HEAVY!r} if m in sys.modules])\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    rc, mods = res.stdout.strip().split(" ", 1)
    return int(rc), eval(mods)  # noqa: S307 - our own repr of a list of str


def test_help_and_argument_errors_load_no_heavy_library():
    assert _loaded_after(["--help"]) == (0, [])
    assert _loaded_after(["step", "--bogus"]) == (2, [])
    assert _loaded_after(["step", "lumped", "--target-deg", "abc"]) == (2, [])


def test_step_lqr_json_loads_neither_sympy_nor_matplotlib_nor_python_control():
    argv = ["step", "lumped", "--lqr", "--Q", "diag(150,1,1,3)", "--R", "1", "--json"]
    rc, mods = _loaded_after(argv)
    assert rc == 0
    assert not {"sympy", "matplotlib", "control"} & set(mods), mods


def test_shipped_lumped_code_matches_the_derivation():
    from flexlink.models import _lumped_generated as gen
    from flexlink.models import lumped

    assert gen.KEY == lumped.derivation_key()  # regenerate: see lumped.generated_source
    eq = lumped.lumped_equations()
    rng = np.random.default_rng(0)
    for _ in range(3):
        args = rng.uniform(0.1, 2.0, len(lumped.PARAM_ORDER))
        np.testing.assert_allclose(gen.A_fn(*args), eq["A_fn"](*args), rtol=1e-13)
        np.testing.assert_allclose(
            np.ravel(gen.B_fn(*args)), np.ravel(eq["B_fn"](*args)), rtol=1e-13
        )


def test_a_changed_derivation_is_generated_once_into_the_user_cache(tmp_path, monkeypatch):
    from flexlink.models import lumped

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setitem(lumped.DERIVATION, "generator", "test-variant")
    lumped.numeric_functions.cache_clear()
    try:
        A_fn, _ = lumped.numeric_functions()
        files = list((tmp_path / "flexlink").glob("lumped-*.py"))
        assert len(files) == 1 and lumped.derivation_key() in files[0].read_text()
        lumped.numeric_functions.cache_clear()
        lumped.lumped_equations.cache_clear()
        # the second call reads the cache: no derivation
        monkeypatch.setattr(lumped, "generated_source", lambda: pytest.fail("derived again"))
        A2, _ = lumped.numeric_functions()
        args = [float(v) for v in range(1, 11)]
        np.testing.assert_allclose(A2(*args), A_fn(*args))
    finally:
        lumped.numeric_functions.cache_clear()


def test_linearize_lumped_matches_appendix_i(appendix_i, capsys):
    from flexlink.cli import main

    assert main(["linearize", "lumped", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    A, B = appendix_i
    np.testing.assert_allclose(d["A"], A, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(d["B"], B, rtol=1e-12)
