"""`nxt-balance compile`: numba's compiled code built into its cache once, up front, with a line for each part.

Without it the first start, preview, robustness estimate and reproduction each wait for the compiler (tens of
seconds on a fresh checkout) with no word of why.  `make run` and `make test` run it before anything else; a
wheel user runs it once after installing.  The parts (sim/studies/compiling.py) compile in worker processes of
their own, as many at once as there are cores; what is already in the cache is loaded, not compiled.
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import TextIO


def _compile_group(index: int) -> float:
    from sim.studies.compiling import GROUPS
    started = time.perf_counter()
    GROUPS[index][2]()
    return time.perf_counter() - started


def chosen(only: str | None, skip: str | None) -> list[int]:
    """The groups asked for (``only`` and ``skip``: comma-separated keys); ValueError naming a wrong key."""
    from sim.studies.compiling import GROUPS
    keys = [key for key, _name, _fn in GROUPS]
    for given in (only, skip):
        for key in (given or "").split(","):
            if key and key not in keys:
                raise ValueError(f"no part {key!r} to compile; the parts are {', '.join(keys)}")
    wanted = set(only.split(",")) if only else set(keys)
    unwanted = set(skip.split(",")) if skip else set()
    return [i for i, key in enumerate(keys) if key in wanted and key not in unwanted]


def compile_all(jobs: int, groups: list[int] | None = None, out: TextIO = sys.stdout) -> float:
    """The groups (default all) compiled or loaded, ``jobs`` processes at once; a line each on ``out``; seconds."""
    from sim.studies.compiling import GROUPS
    todo = list(range(len(GROUPS))) if groups is None else groups
    started = time.perf_counter()
    print(f"nxt-balance: compiling the numerics with numba into its cache ({len(todo)} parts, {jobs} at a time): once "
          "per machine and after a change of the code; cached parts load in a second or two", file=out, flush=True)
    context = multiprocessing.get_context("spawn")        # fresh interpreters: nothing compiled twice in one
    with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
        futures = {pool.submit(_compile_group, i): GROUPS[i][1] for i in todo}
        for done, future in enumerate(as_completed(futures), 1):
            print(f"  [{done}/{len(todo)}] {futures[future]}: {future.result():.1f} s", file=out, flush=True)
    total = time.perf_counter() - started
    print(f"nxt-balance: compiled in {total:.1f} s", file=out, flush=True)
    return total


def cmd_compile(args: argparse.Namespace) -> int:
    try:
        groups = chosen(args.only, args.skip)
    except ValueError as exc:
        print(f"nxt-balance compile: {exc}", file=sys.stderr)
        return 2
    compile_all(max(1, args.jobs or os.cpu_count() or 1), groups)
    return 0


def add_compile_parser(sub: argparse._SubParsersAction) -> None:
    c = sub.add_parser("compile", help="compile the numerics (numba) into its cache now, once per machine, so that "
                                       "no first start, preview, estimate or reproduction waits for the compiler")
    c.add_argument("--jobs", type=int, default=None, help="processes at once (default: one per core)")
    c.add_argument("--only", default=None, metavar="PART[,PART]",
                   help="only these parts: loop, monte-carlo, pid, identification, reference")
    c.add_argument("--skip", default=None, metavar="PART[,PART]", help="all parts but these")
    c.set_defaults(func=cmd_compile)
