"""Mutation benchmark of the decision layer: ``python -m benchmarks.mutation [--quick]``.

A small AST mutator (mutmut-style operators, one mutant at a time) run on
``ecu/fdi/decision.py`` and ``ecu/fdi/diagnosis.py`` against a fast test selection:

* operators: ``+ <-> -``, ``* <-> /``, ``** -> *``, ``//, % -> /, *``; augmented assignments
  likewise; comparisons ``< <-> <=``, ``> <-> >=``, ``== <-> !=``, ``in <-> not in``,
  ``is <-> is not``; ``and <-> or``; ``not x -> x``; ``-x -> x``;
* constants: a number ``n -> n + 1`` (and ``0.5 -> 1.5``), ``True <-> False``, ``None`` kept;
* ``return x -> return None`` (``return`` of a constant ``None`` kept).

Docstrings, annotations and string constants are not mutated.  Nothing is ever written under
the project: the tree is copied (without ``.venv`` / ``.git``) to a temporary directory, a parent
process imports it there once (numpy, the plant, the ECU's speed tables are memoised), and each
mutant runs in a ``fork``-ed child that re-executes the mutated module's compiled AST in place
(rebinding the functions and classes other modules imported from it) and then runs pytest on the
selection with ``-x``.  Exit 0: the mutant survived; a failure or error: killed; no exit within
the timeout (3x the clean run, at least 60 s): timeout.

The tree is the committed ``HEAD`` (``git archive``) plus the selection's test files from the
working copy (``--worktree``: the working copy as it is).  Writes ``benchmarks/mutation.json`` (every mutant: file, line, original and mutated source, outcome,
seconds).  ``--quick``: ``decision.py`` only, unit tests only (a minute).  ``--only ID [ID ...]``
re-runs given mutant ids (``decision:12``) and prints their outcomes without writing the JSON.
One core: ``OPENBLAS_NUM_THREADS=1`` is set before numpy loads; one mutant at a time.
"""

from __future__ import annotations

import argparse
import ast
import copy
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sbwbus.shell import OneLineArgumentParser, run_main

PROG = "python -m benchmarks.mutation"
ROOT = Path(__file__).resolve().parents[1]
#: the project's packages, imported by the parent from the copied tree (:func:`prepare`)
PACKAGES = ("ecu", "plant", "sbwbus", "sbwsim")
TARGETS = {"decision": "ecu/fdi/decision.py", "diagnosis": "ecu/fdi/diagnosis.py"}
MODULES = {"decision": "ecu.fdi.decision", "diagnosis": "ecu.fdi.diagnosis"}
#: fast first: pytest stops at the first failure (``-x``)
#: (tests/unit/test_fdi_bank.py exercises the filter bank alone and takes minutes: not in the selection;
#: tests/integration/test_verdicts.py is the slow full-length version of tests/integration/test_verdicts_fast.py)
SELECTION = ["tests/unit/test_fdi_decision.py", "tests/unit/test_mutation_kills.py", "tests/integration/test_verdicts_fast.py"]
QUICK_SELECTION = ["tests/unit/test_fdi_decision.py"]
RESULTS = ROOT / "benchmarks" / "mutation.json"
IGNORE = shutil.ignore_patterns(".venv", ".git", "__pycache__", "*.egg-info", "mutants", "figures", ".pytest_cache")

_BINOP = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult, ast.Pow: ast.Mult,
          ast.FloorDiv: ast.Div, ast.Mod: ast.Mult}
_CMP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq, ast.NotEq: ast.Eq,
        ast.In: ast.NotIn, ast.NotIn: ast.In, ast.Is: ast.IsNot, ast.IsNot: ast.Is}
_BOOL = {ast.And: ast.Or, ast.Or: ast.And}


# -------------------------------------------------------------------------------- mutants

def _skip_ids(tree: ast.AST) -> set[int]:
    """Nodes never mutated: docstrings, annotations, ``__future__`` imports."""
    skip: set[int] = set()

    def mark(node):
        for sub in ast.walk(node):
            skip.add(id(sub))

    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                mark(body[0])
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            if node.returns is not None:
                mark(node.returns)
            for arg in node.args.args + node.args.kwonlyargs + node.args.posonlyargs:
                if arg.annotation is not None:
                    mark(arg.annotation)
        if isinstance(node, ast.AnnAssign):
            mark(node.annotation)
        if isinstance(node, ast.ImportFrom):
            mark(node)
    return skip


def _sites(node: ast.AST) -> list[tuple[str, object]]:
    """The mutations of one node: (kind, replacement-spec)."""
    out: list[tuple[str, object]] = []
    if isinstance(node, (ast.BinOp, ast.AugAssign)) and type(node.op) in _BINOP:
        out.append(("operator", _BINOP[type(node.op)]))
    elif isinstance(node, ast.Compare):
        for i, op in enumerate(node.ops):
            if type(op) in _CMP:
                out.append(("comparison", (i, _CMP[type(op)])))
    elif isinstance(node, ast.BoolOp):
        out.append(("boolean", _BOOL[type(node.op)]))
    elif isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.Not, ast.USub)):
        out.append(("unary", None))
    elif isinstance(node, ast.Constant):
        v = node.value
        if isinstance(v, bool):
            out.append(("constant", not v))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out.append(("constant", v + 1))
    elif isinstance(node, ast.Return) and node.value is not None and not (
            isinstance(node.value, ast.Constant) and node.value.value is None):
        out.append(("return", None))
    return out


def _apply(node: ast.AST, kind: str, spec) -> ast.AST:
    """A mutated copy of ``node`` (the replacement node)."""
    new = copy.deepcopy(node)
    if kind == "operator":
        new.op = spec()
    elif kind == "comparison":
        i, op = spec
        new.ops[i] = op()
    elif kind == "boolean":
        new.op = spec()
    elif kind == "unary":
        return ast.copy_location(new.operand, node)
    elif kind == "constant":
        new.value = spec
    elif kind == "return":
        new.value = None
    return new


class _Replace(ast.NodeTransformer):
    def __init__(self, target: int, kind: str, spec):
        self.target, self.kind, self.spec, self.index = target, kind, spec, -1
        self.done = None

    def generic_visit(self, node):
        return super().generic_visit(node)

    def visit(self, node):
        self.index += 1
        if self.index == self.target:
            new = _apply(node, self.kind, self.spec)
            self.done = new
            return new
        return self.generic_visit(node)


def _preorder(tree: ast.AST) -> list[ast.AST]:
    """Nodes in the order :class:`_Replace` visits them."""
    out: list[ast.AST] = []

    def walk(node):
        out.append(node)
        for child in ast.iter_child_nodes(node):
            walk(child)

    walk(tree)
    return out


def enumerate_mutants(key: str, source: str) -> list[dict]:
    tree = ast.parse(source)
    skip = _skip_ids(tree)
    mutants = []
    for index, node in enumerate(_preorder(tree)):
        if id(node) in skip:
            continue
        for kind, spec in _sites(node):
            new = _apply(node, kind, spec)
            before, after = ast.get_source_segment(source, node) or ast.unparse(node), ast.unparse(new)
            if ast.unparse(node) == after:
                continue
            if kind == "return":
                before, after = before.splitlines()[0], "return None"
            mutants.append({"id": f"{key}:{len(mutants)}", "file": TARGETS[key], "line": node.lineno, "kind": kind,
                            "original": " ".join(before.split()), "mutated": " ".join(after.split()),
                            "_node": index, "_spec": spec})
    return mutants


def mutated_code(source: str, filename: str, mutant: dict):
    tree = ast.parse(source)
    tr = _Replace(mutant["_node"], mutant["kind"], mutant["_spec"])
    tree = ast.fix_missing_locations(tr.visit(tree))
    assert tr.done is not None
    return compile(tree, filename, "exec")


# --------------------------------------------------------------------------------- runner

def _install(module_name: str, code) -> None:
    """Re-execute ``code`` in the module's namespace and rebind what other modules imported."""
    module = sys.modules[module_name]
    old = dict(module.__dict__)
    exec(code, module.__dict__)
    swap = {id(v): module.__dict__[k] for k, v in old.items()
            if isinstance(v, type) or callable(v) and getattr(v, "__module__", None) == module_name
            if module.__dict__.get(k) is not v}
    for other in list(sys.modules.values()):
        d = getattr(other, "__dict__", None)
        if not d or other is module:
            continue
        for k, v in list(d.items()):
            if id(v) in swap and (isinstance(v, type) or callable(v)):
                d[k] = swap[id(v)]


def _child(tree: Path, selection: list[str], module_name: str | None, code) -> None:
    try:
        if module_name is not None:
            _install(module_name, code)
        import pytest
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        rc = pytest.main(["-x", "-q", "-p", "no:cacheprovider", "-o", "addopts=", "--rootdir", str(tree),
                          *[str(tree / s) for s in selection]])
        os._exit(int(rc))
    except BaseException:  # noqa: BLE001  (the forked child of a mutant: any failure kills it)
        os._exit(3)


def run_one(tree: Path, selection: list[str], module_name: str | None, code, timeout_s: float) -> tuple[str, float]:
    t0 = time.monotonic()
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        _child(tree, selection, module_name, code)
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() - t0 > timeout_s:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return "timeout", time.monotonic() - t0
        time.sleep(0.02)
    rc = os.waitstatus_to_exitcode(status)
    return ("survived" if rc == 0 else "killed"), time.monotonic() - t0


def copy_tree(tree: Path, selection: list[str], worktree: bool) -> str:
    """The tree under test: the committed ``HEAD`` (``git archive``, read-only on the repository)
    with the selection's test files from the working copy (so new tests run before they are
    committed); ``worktree``: the working copy as it is.  Returns the commit (``+dirty``)."""
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()
    if worktree:
        shutil.copytree(ROOT, tree, ignore=IGNORE)
        return head + "+worktree"
    tree.mkdir(parents=True)
    archive = subprocess.run(["git", "archive", "--format=tar", "HEAD"], cwd=ROOT, capture_output=True, check=True)
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive.stdout, check=True)
    for rel in selection:
        shutil.copy2(ROOT / rel, tree / rel)
    return head


def _project_modules() -> list[str]:
    return [name for name in sys.modules if name.split(".")[0] in PACKAGES]


def prepare(tree: Path) -> None:
    """Import the copied tree once in this (parent) process and warm its memoised tables.

    The modules of the project imported so far (the shell, :mod:`sbwbus.shell`, which read the
    command line) are dropped first: every module of the project then comes from the copy."""
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    for name in _project_modules():
        del sys.modules[name]
    sys.path.insert(0, str(tree))
    os.chdir(tree)
    from sbwbus.blas import limit_threads
    limit_threads()
    import ecu.fdi.diagnosis                     # noqa: F401
    for name in MODULES.values():
        mod = sys.modules[name]
        if not Path(mod.__file__).resolve().is_relative_to(tree.resolve()):
            raise SystemExit(f"{name} imported from {mod.__file__}, not from the copy {tree}")
    import sbwsim.lockstep                       # noqa: F401
    from ecu.calibration import load_calibration
    from ecu.fdi.core import speed_tables
    speed_tables(load_calibration().with_period(0.01))
    speed_tables(load_calibration())
    for name in _project_modules():
        where = getattr(sys.modules[name], "__file__", None)
        if where is not None and not Path(where).resolve().is_relative_to(tree.resolve()):
            raise SystemExit(f"{name} imported from {where}, not from the copy {tree}")


def build_parser() -> OneLineArgumentParser:
    ap = OneLineArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="decision.py only, unit tests only")
    ap.add_argument("--only", nargs="+", metavar="ID", help="re-run these mutant ids, print, write nothing")
    ap.add_argument("--worktree", action="store_true", help="test the working copy instead of HEAD")
    ap.add_argument("--output", type=Path, default=RESULTS)
    return ap


def main(argv: list[str] | None = None) -> int:
    return run_main(PROG, build_parser, _main, argv)


def _main(args: argparse.Namespace, argv: list[str]) -> int:
    keys = ["decision"] if args.quick else list(TARGETS)
    if args.only:
        keys = sorted({i.split(":")[0] for i in args.only})
    selection = QUICK_SELECTION if args.quick else SELECTION
    selection = [s for s in selection if (ROOT / s).exists()]
    tmp = Path(tempfile.mkdtemp(prefix="mut-tree-"))
    tree = tmp / "tree"
    commit = copy_tree(tree, selection, args.worktree)
    sources = {k: (tree / TARGETS[k]).read_text() for k in keys}
    mutants = [m for k in keys for m in enumerate_mutants(k, sources[k])]
    if args.only:
        mutants = [m for m in mutants if m["id"] in set(args.only)]
    try:
        prepare(tree)
        outcome, clean_s = run_one(tree, selection, None, None, 3600.0)
        print(f"clean run of {' '.join(selection)}: {outcome} in {clean_s:.1f} s", flush=True)
        if outcome != "survived":
            print("the selection fails on the unmutated code", file=sys.stderr)
            return 1
        timeout = max(60.0, 3.0 * clean_s)
        t0 = time.monotonic()
        for n, m in enumerate(mutants, 1):
            code = mutated_code(sources[m["id"].split(":")[0]], str(tree / m["file"]), m)
            m["outcome"], m["seconds"] = run_one(tree, selection, MODULES[m["id"].split(":")[0]], code, timeout)
            mark = {"killed": ".", "survived": "S", "timeout": "T"}[m["outcome"]]
            if m["outcome"] != "killed" or args.only:
                print(f"[{n}/{len(mutants)}] {m['outcome']:8s} {m['id']:14s} {m['file']}:{m['line']}  "
                      f"{m['original']}  ->  {m['mutated']}", flush=True)
            else:
                print(mark, end="", flush=True)
        total = time.monotonic() - t0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    counts = {o: sum(m["outcome"] == o for m in mutants) for o in ("killed", "survived", "timeout")}
    print(f"\n{len(mutants)} mutants in {total:.0f} s: {counts}")
    if args.only:
        return 0
    per_file = {TARGETS[k]: {o: sum(m["outcome"] == o for m in mutants if m["file"] == TARGETS[k])
                             for o in ("killed", "survived", "timeout")} for k in keys}
    result = {"commit": commit, "tool": "benchmarks.mutation (own AST mutator, mutmut-style operators)",
              "command": "python -m benchmarks.mutation" + (" --quick" if args.quick else ""),
              "selection": selection, "clean_run_s": round(clean_s, 2), "timeout_s": round(timeout, 1),
              "total_s": round(total, 1), "counts": counts, "per_file": per_file,
              "mutants": [{k: v for k, v in m.items() if not k.startswith("_")} for m in mutants]}
    for m in result["mutants"]:
        m["seconds"] = round(m["seconds"], 2)
    args.output.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
