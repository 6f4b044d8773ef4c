"""`nxt-balance compile`: the parts of the numerics compiled (or loaded) into numba's cache, a line each."""
import subprocess
import sys

import pytest

from service.cli.compile_step import chosen
from sim.studies.compiling import GROUPS
from tests.helpers import ROOT


def test_the_parts_are_chosen_by_key_and_a_wrong_key_is_named():
    keys = [key for key, _name, _fn in GROUPS]
    assert chosen(None, None) == list(range(len(GROUPS)))
    assert chosen("loop", None) == [keys.index("loop")]
    assert keys.index("loop") not in chosen(None, "loop") and len(chosen(None, "loop")) == len(GROUPS) - 1
    with pytest.raises(ValueError, match="'lop'.*loop, monte-carlo"):
        chosen("lop", None)


def test_compile_says_what_it_compiles_and_how_long_each_part_took():
    proc = subprocess.run([sys.executable, "-m", "service.cli", "compile", "--only", "identification,loop"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("nxt-balance: compiling the numerics") and "2 parts" in lines[0]
    assert sorted(line.split("] ")[1].split(":")[0] for line in lines[1:3]) == sorted(
        name for key, name, _fn in GROUPS if key in ("identification", "loop"))
    assert lines[-1].startswith("nxt-balance: compiled in ")


def test_a_wrong_part_is_refused_before_anything_compiles():
    proc = subprocess.run([sys.executable, "-m", "service.cli", "compile", "--skip", "everything"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "no part 'everything'" in proc.stderr and proc.stdout == ""
