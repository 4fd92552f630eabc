"""Hostile model files: each ends quickly with a model or exit 2 and one ``error:`` line.

Each file is generated in ``tmp_path`` and checked in a subprocess with a generous
deadline (``timeout``), so a hang or a blow-up fails the test instead of the suite;
no timing is asserted beyond the deadline.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

HEAD = 'format_version = 1\nname = "h"\n'
DEADLINE = 60.0  # seconds: far above the 10 s a model file may take
_MAIN = "import sys; from flexlink.cli import main; sys.exit(main(sys.argv[1:]))"


def _flexlink(*argv: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    src = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src")
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run(
        [sys.executable, "-c", _MAIN, *argv],
        capture_output=True,
        text=True,
        timeout=DEADLINE,
        env=env,
    )


def _refused(proc: subprocess.CompletedProcess[str], needle: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert "Traceback" not in proc.stderr
    assert needle in lines[0], lines[0]


def written_out(n: int) -> str:
    """``n`` stages (1-junction, I, R) written out one element table each."""
    out = [HEAD, '[[elements]]\nname = "u"\nkind = "Se"\neffort = { input = "u" }\n']
    for k in range(n):
        out.append(f'[[elements]]\nname = "j{k}"\nkind = "1"\n')
        out.append(f'[[elements]]\nname = "m{k}"\nkind = "I"\nI = 1.0\n')
        out.append(f'[[elements]]\nname = "r{k}"\nkind = "R"\nR = 0.5\n')
    out.append('[[bonds]]\nfrom = "u"\nto = "j0"\n')
    for k in range(n):
        out.append(f'[[bonds]]\nfrom = "j{k}"\nto = "m{k}"\n')
        out.append(f'[[bonds]]\nfrom = "j{k}"\nto = "r{k}"\n')
    return "".join(out)


def repeated(n: int) -> str:
    """A chain of ``n`` cells whose inertias are all rigidly joined (derivative causality)."""
    return (
        HEAD
        + f"""[capsules.cell]
ports = ["a", "b"]
elements = [{{ name = "j", kind = "1" }}, {{ name = "m", kind = "I", I = 1.0 }}, {{ name = "p", kind = "0" }}]
bonds = [["j", "m"], ["j", "p"]]
expose = {{ a = "j", b = "p" }}

[[elements]]
name = "u"
kind = "Se"
effort = {{ input = "u" }}

[[elements]]
name = "end"
kind = "R"
R = 1.0

[[instances]]
name = "c"
capsule = "cell"
repeat = {n}
link = ["b", "a"]

[[bonds]]
from = "u"
to = "c:a"

[[bonds]]
from = "c:b"
to = "end"
"""
    )


def test_integer_too_large_for_a_float(tmp_path):
    p = tmp_path / "big.toml"
    p.write_text(HEAD + "[parameters]\nR = { value = 1" + "0" * 400 + " }\n")
    proc = _flexlink("check", str(p))
    _refused(proc, "too large for a float")
    assert f"{p}:4:" in proc.stderr
    # an element value, and an integer beyond what Python converts to text
    p.write_text(written_out(1).replace("R = 0.5", "R = 1" + "0" * 400))
    _refused(_flexlink("check", str(p)), "too large for a float")
    p.write_text(HEAD + "[parameters]\nR = " + "1" * 5000 + "\n")
    _refused(_flexlink("check", str(p)), "integer literal too large")


def test_long_dotted_key_refused_before_parsing(tmp_path):
    p = tmp_path / "dotted.toml"
    p.write_text(HEAD + ".".join(f"a{i}" for i in range(40_000)) + " = 1\n")
    _refused(_flexlink("check", str(p)), "dotted parts")
    p.write_text(HEAD + "x = { " + ".".join("0" * 40_000) + " = 1 }\n")
    _refused(_flexlink("check", str(p)), "dotted parts")
    p.write_text(HEAD + "x = " + "[" * 5000 + "]" * 5000 + "\n")
    _refused(_flexlink("check", str(p)), "nested")


def test_written_out_elements_load(tmp_path):
    p = tmp_path / "chain.toml"
    p.write_text(written_out(4000))  # 12,001 elements, 8,001 bonds, one table each
    proc = _flexlink("linearize", str(p), "--out", str(tmp_path / "chain.npz"))
    assert proc.returncode == 0, proc.stderr


def test_repeated_elements_refused_by_cost(tmp_path):
    p = tmp_path / "rep.toml"
    p.write_text(repeated(249_999))
    _refused(_flexlink("check", str(p)), "repeat = 249999 must be between 1 and")
    # under the repeat limit, over the cost: 3 elements and 3 bonds per cell
    p.write_text(repeated(20_000))
    _refused(_flexlink("check", str(p)), "estimated cost of 120003")
    # below the element limit, but every inertia rigidly joined to the next
    p.write_text(repeated(8_000))
    _refused(_flexlink("check", str(p)), "derivative causality")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="named pipes need POSIX")
def test_named_pipe_refused_without_blocking(tmp_path):
    fifo = tmp_path / "model.toml"
    os.mkfifo(fifo)
    _refused(_flexlink("check", str(fifo)), "named pipe")


def _oscillator(inductance: str, modulus: str) -> str:
    return (
        HEAD
        + f"""
[[elements]]
name = "V"
kind = "Se"
effort = {{ input = "V" }}
[[elements]]
name = "j"
kind = "1"
[[elements]]
name = "T"
kind = "MTF"
n = "{modulus}"
[[elements]]
name = "k"
kind = "1"
[[elements]]
name = "L"
kind = "I"
I = {inductance}
[[elements]]
name = "R"
kind = "R"
R = 2.0
[[elements]]
name = "C"
kind = "C"
C = 0.5
[[bonds]]
from = "V"
to = "j"
[[bonds]]
from = "j"
to = "T:1"
[[bonds]]
from = "T:2"
to = "k"
[[bonds]]
from = "k"
to = "L"
[[bonds]]
from = "k"
to = "R"
[[bonds]]
from = "k"
to = "C"
"""
    )


def test_time_varying_modulus_warned(tmp_path):
    p = tmp_path / "mtf.toml"
    p.write_text(_oscillator("1.0", "2 + sin(t)"))
    proc = _flexlink("linearize", str(p), "--json")
    assert proc.returncode == 0, proc.stderr
    assert "warning: 'T' has a time-varying modulus" in proc.stderr
    assert "t = 0" in proc.stderr
    p.write_text(_oscillator("1.0", "2"))
    proc = _flexlink("linearize", str(p), "--json")
    assert proc.returncode == 0 and proc.stderr == ""


def test_negative_storage_refused_unless_allowed(tmp_path):
    p = tmp_path / "neg.toml"
    p.write_text(_oscillator("-1.0", "2"))
    for cmd in ("check", "linearize"):
        _refused(_flexlink(cmd, str(p)), "'L' (I) has I = -1")
        assert _flexlink(cmd, str(p), "--allow-nonphysical", "--json").returncode == 0
    p.write_text(_oscillator("1.0", "2").replace("R = 2.0", "R = -2.0"))
    _refused(_flexlink("linearize", str(p)), "has R = -2")
