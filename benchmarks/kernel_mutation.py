"""Sampled mutation check of the compiled decision kernel: ``python -m benchmarks.kernel_mutation``.

:mod:`benchmarks.mutation` mutates the Python decision layer; the product runs
``ecu/fdi/diagnosiskernel.py`` (numba) instead, whose comparisons mirror it.  This tool flips one
comparison of that kernel's decision functions at a time (``< <-> <=``, ``> <-> >=``,
``== <-> !=``) and runs the product-path tests on it.  Each mutant needs a numba recompile of
:func:`~ecu.fdi.diagnosiskernel.diagnosis_step` (about 30 s), so the default is a fixed sample of
the decision comparisons (``--all``: every one).

Nothing is written under the project: the tree (committed ``HEAD`` plus the selection's test files
from the working copy, as in :mod:`benchmarks.mutation`) is copied to a temporary directory, the
mutated module is written there (``ast.unparse``: comments dropped, logic unchanged), and every
test run gets that directory's own ``NUMBA_CACHE_DIR`` (shared by the mutants of one run: the
unmutated ``kernel.py`` entries are reused, the kernel's own entries are invalidated by the
changed file).  ``kernel.py`` is never mutated, so ``KERNEL_SOURCE_SHA256`` stays valid.  Each
mutant runs ``pytest -x`` on :data:`SELECTION` in a subprocess; a failure kills it, no exit within
the timeout is a timeout.  Prints one line per mutant and writes ``--output`` (JSON) if given.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.mutation import _apply, _preorder, _skip_ids, copy_tree
from sbwbus.shell import OneLineArgumentParser, run_main

PROG = "python -m benchmarks.kernel_mutation"
ROOT = Path(__file__).resolve().parents[1]
TARGET = "ecu/fdi/diagnosiskernel.py"
#: the kernel's decision functions (the bank's arithmetic is kernel.py, tested against its oracle elsewhere)
FUNCTIONS = ("_cusum", "_hidden", "_confirmable", "_strongest_rival", "_undecided", "_confirmed", "_decide",
             "diagnosis_step")
SELECTION = ["tests/unit/test_mutation_kills.py", "tests/integration/test_verdicts_fast.py"]
_FLIP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq, ast.NotEq: ast.Eq}
#: the default sample: the decision comparisons (thresholds, ties, the restart, the best explanation)
SAMPLE = ("_cusum:0", "_hidden:1", "_confirmable:1", "_confirmable:3", "_confirmable:4", "_strongest_rival:1",
          "_strongest_rival:2", "_undecided:0", "_undecided:1", "_undecided:2", "_undecided:3", "_undecided:4",
          "_confirmed:1", "_confirmed:2", "diagnosis_step:2", "diagnosis_step:4", "diagnosis_step:5", "_decide:1",
          "_decide:2", "_decide:3")


def enumerate_mutants(source: str) -> list[dict]:
    """Comparison flips inside :data:`FUNCTIONS`, numbered per function (``_decide:0``)."""
    tree = ast.parse(source)
    skip = _skip_ids(tree)
    owner: dict[int, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and node.name in FUNCTIONS:
            for sub in ast.walk(node):
                owner[id(sub)] = node.name
    mutants, count = [], {name: 0 for name in FUNCTIONS}
    for index, node in enumerate(_preorder(tree)):
        if id(node) in skip or id(node) not in owner or not isinstance(node, ast.Compare):
            continue
        for i, op in enumerate(node.ops):
            if type(op) not in _FLIP:
                continue
            name = owner[id(node)]
            new = _apply(node, "comparison", (i, _FLIP[type(op)]))
            mutants.append({"id": f"{name}:{count[name]}", "line": node.lineno,
                            "original": " ".join((ast.get_source_segment(source, node) or "").split()),
                            "mutated": " ".join(ast.unparse(new).split()), "_node": index, "_op": i})
            count[name] += 1
    return mutants


def mutated_source(source: str, mutant: dict) -> str:
    tree = ast.parse(source)
    nodes = _preorder(tree)
    node = nodes[mutant["_node"]]
    node.ops[mutant["_op"]] = _FLIP[type(node.ops[mutant["_op"]])]()
    return ast.unparse(tree) + "\n"


def run_tests(tree: Path, env: dict, timeout_s: float) -> tuple[str, float]:
    t0 = time.monotonic()
    try:
        proc = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-o", "addopts=",
                               "--rootdir", str(tree), *SELECTION], cwd=tree, env=env, capture_output=True,
                              timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return "timeout", time.monotonic() - t0
    return ("survived" if proc.returncode == 0 else "killed"), time.monotonic() - t0


def build_parser() -> OneLineArgumentParser:
    ap = OneLineArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("--all", action="store_true", help="every decision comparison, not the sample")
    ap.add_argument("--only", nargs="+", metavar="ID", help="these mutant ids (e.g. _decide:0)")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--output", type=Path, help="write the outcomes (JSON)")
    return ap


def main(argv: list[str] | None = None) -> int:
    return run_main(PROG, build_parser, _main, argv)


def _main(args: argparse.Namespace, argv: list[str]) -> int:
    source = (ROOT / TARGET).read_text()
    mutants = enumerate_mutants(source)
    if args.list:
        for m in mutants:
            print(f"{m['id']:22s} {TARGET}:{m['line']}  {m['original']}  ->  {m['mutated']}")
        return 0
    wanted = set(args.only) if args.only else None if args.all else set(SAMPLE)
    if wanted is not None:
        unknown = wanted - {m["id"] for m in mutants}
        if unknown:
            raise SystemExit(f"unknown mutant ids: {sorted(unknown)}")
        mutants = [m for m in mutants if m["id"] in wanted]
    tmp = Path(tempfile.mkdtemp(prefix="kmut-"))
    tree = tmp / "tree"
    commit = copy_tree(tree, SELECTION, worktree=False)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", SBW_SKIP_VCAN="1", NUMBA_CACHE_DIR=str(tmp / "numba"))
    env.pop("PYTHONPATH", None)
    try:
        where = subprocess.run([sys.executable, "-c", "import ecu.fdi.diagnosiskernel as m; print(m.__file__)"],
                               cwd=tree, env=env, capture_output=True, text=True, check=True).stdout.strip()
        if not Path(where).resolve().is_relative_to(tree.resolve()):
            raise SystemExit(f"the kernel is imported from {where}, not from the copy {tree}")
        target = tree / TARGET
        clean = target.read_text()
        # the control: the unmutated module as the mutants are written (ast.unparse), so that a
        # kill is the mutation's and not the rewriting's
        target.write_text(ast.unparse(ast.parse(clean)) + "\n")
        outcome, clean_s = run_tests(tree, env, 3600.0)
        target.write_text(clean)
        print(f"clean run (unparsed module, compile included) of {' '.join(SELECTION)}: {outcome} in {clean_s:.1f} s",
              flush=True)
        if outcome != "survived":
            return 1
        timeout = max(300.0, 3.0 * clean_s)
        for n, m in enumerate(mutants, 1):
            target.write_text(mutated_source(clean, m))
            m["outcome"], m["seconds"] = run_tests(tree, env, timeout)
            target.write_text(clean)
            print(f"[{n}/{len(mutants)}] {m['outcome']:8s} {m['id']:20s} {TARGET}:{m['line']}  {m['original']}  ->  "
                  f"{m['mutated']}  ({m['seconds']:.0f} s)", flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    counts = {o: sum(m.get("outcome") == o for m in mutants) for o in ("killed", "survived", "timeout")}
    print(counts)
    if args.output:
        args.output.write_text(json.dumps({"commit": commit, "target": TARGET, "selection": SELECTION,
                                           "counts": counts, "mutants": [{k: v for k, v in m.items()
                                                                          if not k.startswith("_")}
                                                                         for m in mutants]}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
