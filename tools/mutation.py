#!/usr/bin/env python3
"""Mutation testing of dhc_ros's control and vision core (`make mutation`; slow, not in `make test`).

Each target module is mutated one change at a time, and every mutant is run against that
module's OWN tests (TARGETS). A mutant is killed when the tests fail (or time out); it survives
when they pass. The score of a module is killed / (mutants - listed equivalents).

The mutants are mutmut's (3.10.0, mutmut/mutation/mutators.py): its default operators, every
one of them, applied to the same code (function and method bodies and their simple defaults;
never annotations, decorators, docstrings, f-string text, or the calls len() and isinstance()).
`--compare-mutmut` checks, line by line, that mutmut's own generator makes the same count. They are
re-implemented here on the standard library's ast because mutmut's runner does not fit: it copies
the package into mutants/ and swaps functions through trampolines, which skips every decorated
function (the supervisor's @property state, control's cached solution selection), and it wants
its [mutmut] section in setup.cfg or pyproject.toml. Here decorated functions are mutated too.

How a target runs (the working tree is never written):
  1. The module is read once; the mutants and every run below use that text (an edit made while
     the target runs is reported, and fails the run).
  2. A clean run in a forked child that imports the tree afresh: it must pass; it gives each
     test's duration and which of the module's functions run while importing and collecting.
  3. One pytest session in this process collects the module's tests once, then forks one child
     per mutant: the child gives the mutated function the mutant's code object (every reference
     to it sees the change: from-imports, bound methods, properties, caches) and runs the
     collected tests, the ones that killed mutants before first, then the fastest, stopping at
     the first failure. No pytest start-up and no collection per mutant.
  4. Mutants of functions that run at import time, of default values, and the FIXED ones are
     imported afresh in a child instead (pytest from the start there).
A mutant that makes the tests fail, or run longer than 3 x the clean run + 10 s (or one test longer
than 3 x its clean time + 10 s), is killed (a timeout).
Hypothesis runs derandomized, without its database and without shrinking.

The operators (mutmut's names):
  number              an int or float literal n -> n + 1
  string.wrap/lower/upper  'text' -> 'XXtextXX', lower case, upper case (single-quoted only)
  name                True <-> False, deepcopy -> copy
  assignment          a = b -> a = None (a = None -> a = '')
  assignment.augmented  a += b -> a = b
  operator.unary      not x -> x, ~x -> x
  operator            + <-> -, * <-> /, // -> /, % -> /, ** -> *, << <-> >>, & <-> |, ^ -> &,
                      unary - <-> +, < <-> <=, > <-> >=, == <-> !=, and <-> or, the augmented forms
  keyword             is <-> is not, in <-> not in, break -> return, continue -> break
  argument.removal    f(a, b) -> f(None, b), f(a, None), f(b), f(a)
  argument.keyword    dict(a=b) -> dict(aXX=b)
  string.method.swap  lower <-> upper, lstrip <-> rstrip, find <-> rfind, split <-> rsplit, ...
  lambda              lambda: x -> lambda: None
  if_expression       a if c else b -> a if (c) and False else b, a if (c) or True else b
  match               drop one case

Besides the generated mutants, FIXED lists seeded bugs that must always die (issue 24):
test/core/test_fixed_mutants.py applies each to a copy of its module in `make test`.

Equivalent mutants (no test can tell them from the original) are listed, each with its reason,
in tools/mutation-equivalent.txt; they are still run, and one that is killed is reported as a
stale entry. The list may hold at most 10 % of the mutants.

Usage (make mutation runs the first line):
  .venv/bin/python tools/mutation.py                 # every target, 1 job per core
  .venv/bin/python tools/mutation.py control ramp    # some targets
  .venv/bin/python tools/mutation.py --list control  # print the mutants, run nothing
  .venv/bin/python tools/mutation.py --jobs 1 --json /tmp/mutation.json
Exit status: 0 when every target meets its required score, every FIXED mutant dies, no listed
equivalent is killed and the list is within bounds; 1 otherwise; 2 on a failing clean run.
"""

from __future__ import annotations

import argparse
import ast
import copy
import gc
import glob
import importlib.abc
import importlib.util
import json
import os
import re
import signal
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EQUIVALENT_FILE = ROOT / 'tools' / 'mutation-equivalent.txt'
MUTMUT_VERSION = '3.10.0'  # whose default operators these are
# The plugins the tests need (entry-point autoloading is off in the children: it is slow), and
# options that only make a run cheaper: no cache written, no assertion rewriting (a failing
# assert still fails), no gc.collect at the end of each run.
PYTEST_PLUGINS = ('_hypothesis_pytestplugin', 'pytest_timeout')
PYTEST_ARGS = ('-p', 'no:cacheprovider', '--assert=plain', '-p', 'no:unraisableexception')


@dataclass(frozen=True)
class Target:
    """A module under mutation and the tests its mutants run against."""

    name: str
    source: str  # path relative to ROOT
    tests: tuple[str, ...]  # globs relative to ROOT, in this order
    required: float = 0.90  # killed fraction required
    functions: tuple[str, ...] = ()  # qualname globs to mutate (empty: all)


TARGETS = (
    Target('control', 'dhc_ros/core/control.py', ('test/core/test_control*.py',)),
    # saturate_twist (keep_direction) lives in vehicle.py; control.py's commands are its users.
    Target('vehicle', 'dhc_ros/core/vehicle.py', ('test/core/test_vehicle*.py', 'test/core/test_control.py'),
           functions=('Limits.*', 'saturate_twist', 'saturate')),
    Target('homography', 'dhc_ros/core/homography.py', ('test/core/test_homography*.py',)),
    Target('normal_estimate', 'dhc_ros/core/normal_estimate.py', ('test/core/test_normal_estimate*.py',)),
    Target('supervisor', 'dhc_ros/behavior/supervisor.py', ('test/behavior/test_supervisor*.py',), 1.0),
    Target('ramp', 'dhc_ros/core/ramp.py', ('test/core/test_ramp*.py',), 1.0),
    Target('tracker_gates', 'dhc_ros/core/tracker_gates.py',
           ('test/core/test_tracker_gates*.py', 'test/core/test_feature_tracker.py')),
    Target('robust_fit', 'dhc_ros/core/robust_fit.py', ('test/core/test_robust_fit*.py',)),
    Target('lens', 'dhc_ros/core/lens.py', ('test/core/test_lens*.py',)),
    Target('camera_mount', 'dhc_ros/core/camera_mount.py', ('test/core/test_camera_mount*.py',)),
    # The faster-law module (issue 25); issue 24: the modules later issues add join the set.
    Target('convergence', 'dhc_ros/core/convergence.py', ('test/core/test_convergence*.py',)),
)

# Seeded bugs that must die (issue 24): (target, key, original text, mutated text, test ids).
# test/core/test_fixed_mutants.py applies each to a copy of the module and runs `tests` (a
# quick subset of the module's tests, which must fail); this runner runs the module's whole
# tests on them. The original text must occur exactly once in the module.
FIXED = (
    dict(target='control', key='yaw rate uses c1 instead of c2',
         old='raw = (-cfg.c1 * t3, cfg.c1 * t1, cfg.c2 * w)',
         new='raw = (-cfg.c1 * t3, cfg.c1 * t1, cfg.c1 * w)',
         tests=('test/core/test_control.py::test_each_gain_acts_on_its_own_axis_with_its_own_value',)),
    dict(target='vehicle', key='keep_direction scales a small command up to the limit',
         old='ratio = max(abs(vx) / limits.vx_max, abs(vy) / limits.vy_max, 1.0)',
         new='ratio = max(abs(vx) / limits.vx_max, abs(vy) / limits.vy_max)',
         tests=('test/core/test_control.py::test_a_small_command_is_not_scaled_up_to_the_limit',
                'test/core/test_control.py::test_saturation_never_enlarges_a_command_and_keeps_its_direction')),
    dict(target='control', key='c1 = 0 accepted', old='if self.c1 >= 0:', new='if self.c1 > 0:',
         tests=('test/core/test_control.py::test_zero_gains_are_refused',)),
    dict(target='homography', key='depth-vote tie gives the negative sign',
         old='return np.count_nonzero(depth_score > 0) >= np.count_nonzero(depth_score < 0)',
         new='return np.count_nonzero(depth_score > 0) > np.count_nonzero(depth_score < 0)',
         tests=('test/core/test_homography.py::test_a_tied_depth_vote_keeps_the_sign',)),
)

# ---------------------------------------------------------------------------------------------
# The operators (mutmut 3.10.0's defaults, see the module docstring)

_BINOP = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult, ast.FloorDiv: ast.Div,
          ast.Mod: ast.Div, ast.LShift: ast.RShift, ast.RShift: ast.LShift, ast.BitAnd: ast.BitOr,
          ast.BitOr: ast.BitAnd, ast.BitXor: ast.BitAnd, ast.Pow: ast.Mult}
_CMPOP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq,
          ast.NotEq: ast.Eq}
_CMPKW = {ast.Is: ast.IsNot, ast.IsNot: ast.Is, ast.In: ast.NotIn, ast.NotIn: ast.In}
_SYMBOL = {ast.Add: '+', ast.Sub: '-', ast.Mult: '*', ast.Div: '/', ast.FloorDiv: '//', ast.Mod: '%',
           ast.LShift: '<<', ast.RShift: '>>', ast.BitAnd: '&', ast.BitOr: '|', ast.BitXor: '^',
           ast.Pow: '**', ast.Lt: '<', ast.LtE: '<=', ast.Gt: '>', ast.GtE: '>=', ast.Eq: '==',
           ast.NotEq: '!=', ast.Is: 'is', ast.IsNot: 'is not', ast.In: 'in', ast.NotIn: 'not in',
           ast.And: 'and', ast.Or: 'or', ast.UAdd: 'unary +', ast.USub: 'unary -'}
_STR_SWAP = {'lower': 'upper', 'upper': 'lower', 'lstrip': 'rstrip', 'rstrip': 'lstrip', 'find': 'rfind',
             'rfind': 'find', 'ljust': 'rjust', 'rjust': 'ljust', 'index': 'rindex', 'rindex': 'index',
             'removeprefix': 'removesuffix', 'removesuffix': 'removeprefix', 'partition': 'rpartition',
             'rpartition': 'partition'}
_NEVER_CALLS = {'len', 'isinstance'}
_NEVER_FUNCTIONS = {'__getattribute__', '__setattr__', '__new__'}
_ENUM_BASES = {'Enum', 'IntEnum', 'StrEnum', 'Flag', 'IntFlag'}
# mutmut's NON_ESCAPE_SEQUENCE: case changes leave escape sequences alone.
_ESCAPE = re.compile(r'\\x[0-9a-fA-F]{2}|\\u[0-9a-fA-F]{4}|\\U[0-9a-fA-F]{8}|\\N\{[^}]+\}'
                     r'|(\\.)|((?<!\\)[^\\]+)')


@dataclass
class Mutant:
    """One mutation of one module."""

    target: str
    index: int
    path: str
    line: int
    col: int
    function: str
    op: str
    before: str
    after: str
    key: str = ''
    status: str = ''  # killed, timeout, survived, error
    killer: str = ''
    seconds: float = 0.0
    equivalent: str = ''  # the reason, when listed in EQUIVALENT_FILE
    fixed: bool = False
    in_signature: bool = False  # a default value: evaluated at definition time
    fn_line: int = 0  # first line of the function (its first decorator's)
    fresh: bool = False  # run by importing the mutated module afresh (else: code swap)
    # How to make it: a node index and an edit (generated), or a text patch (FIXED).
    node: int = -1
    edit: tuple = field(default_factory=tuple)
    patch: tuple = field(default_factory=tuple)

    @property
    def where(self) -> str:
        return f'{self.path}:{self.line}'


def _short(text: str, width: int = 70) -> str:
    text = ' '.join(text.split())
    return text if len(text) <= width else text[:width - 3] + '...'


def _case(value: str, change) -> str:
    return _ESCAPE.sub(lambda m: change(m.group(2)) if m.group(2) else m.group(0), value)


class _Generator:
    """Lists the mutants of one module: (node index, edit) pairs on the module's ast."""

    def __init__(self, source: str, functions: tuple[str, ...]):
        self.source = source
        self.lines = source.splitlines()
        self.tree = ast.parse(source)
        self.nodes = list(ast.walk(self.tree))
        self.index = {id(n): i for i, n in enumerate(self.nodes)}
        self.functions = functions
        # (node index, qualname, op, edit, in the signature, first line of the function)
        self.found: list[tuple[int, str, str, tuple, bool, int]] = []

    # -- walking ------------------------------------------------------------------------------
    def run(self) -> list[tuple[int, str, str, tuple, bool, int]]:
        for stmt in self.tree.body:
            if isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef)):
                self._function(stmt, stmt.name)
            elif isinstance(stmt, ast.ClassDef) and not self._protocol(stmt):
                enum = any(isinstance(b, ast.Name) and b.id in _ENUM_BASES for b in stmt.bases)
                for sub in stmt.body:
                    if isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef)):
                        if enum and sub.name in ('__init__', '_generate_next_value_'):
                            continue
                        self._function(sub, f'{stmt.name}.{sub.name}')
        return self.found

    @staticmethod
    def _protocol(cls: ast.ClassDef) -> bool:
        for b in cls.bases:
            b = b.value if isinstance(b, ast.Subscript) else b
            if (isinstance(b, ast.Name) and b.id == 'Protocol') or (isinstance(b, ast.Attribute)
                                                                     and b.attr == 'Protocol'):
                return True
        return False

    def _function(self, fn, qualname: str) -> None:
        if fn.name in _NEVER_FUNCTIONS:
            return
        if self.functions and not any(_fnmatch(qualname, p) for p in self.functions):
            return
        self._qual = qualname
        self._fn_line = fn.decorator_list[0].lineno if fn.decorator_list else fn.lineno
        self._in_sig = True
        self._signature(fn)
        self._in_sig = False
        for stmt in fn.body:
            self._visit(stmt)

    def _signature(self, fn) -> None:
        # Defaults run at definition time: only simple ones (a name, a number, a string) mutate.
        a = fn.args
        for default in [*a.defaults, *(d for d in a.kw_defaults if d is not None)]:
            if isinstance(default, ast.Name) or (isinstance(default, ast.Constant)
                                                 and not isinstance(default.value, bytes)):
                self._visit(default)
            elif isinstance(default, ast.UnaryOp) and isinstance(default.operand, ast.Constant):
                pass  # mutmut: a signed number is an expression, not a simple default

    def _visit(self, node) -> None:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):  # nested: its body, not its decorators
            self._signature(node)  # a nested default is evaluated when the outer function runs
            for stmt in node.body:
                self._visit(stmt)
            return
        if isinstance(node, ast.ClassDef):
            for stmt in node.body:
                self._visit(stmt)
            return
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _NEVER_CALLS:
            return
        if isinstance(node, ast.Lambda):
            self._mutations(node)
            self._visit(node.body)
            return
        if isinstance(node, ast.JoinedStr):  # f-string: its expressions, not its text
            for v in node.values:
                if isinstance(v, ast.FormattedValue):
                    self._visit(v.value)
            return
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) \
                and isinstance(node.value.value, str) and self._triple(node.value):
            return  # a docstring
        self._mutations(node)
        for name, value in ast.iter_fields(node):
            if name in ('annotation', 'returns', 'decorator_list', 'type_comment'):
                continue
            if isinstance(value, list):
                for v in value:
                    if isinstance(v, ast.AST):
                        self._visit(v)
            elif isinstance(value, ast.AST):
                self._visit(value)

    def _triple(self, node: ast.Constant) -> bool:
        text = self.lines[node.lineno - 1].encode()[node.col_offset:].decode(errors='replace')
        text = text.lstrip('rRbBuU')
        return text.startswith('"""') or text.startswith("'''")

    def _add(self, node, op: str, *edit) -> None:
        self.found.append((self.index[id(node)], self._qual, op, edit, self._in_sig, self._fn_line))

    # -- the operators -----------------------------------------------------------------------------
    def _mutations(self, node) -> None:
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, bool):
                self._add(node, 'name', 'const', not v)
            elif isinstance(v, (int, float)):
                nv = v + 1
                if not (isinstance(nv, float) and nv in (float('inf'), float('-inf'))):
                    self._add(node, 'number', 'const', nv)
            elif isinstance(v, complex):
                self._add(node, 'number', 'const', v + 1j)
            elif isinstance(v, (str, bytes)) and not self._triple(node):
                self._strings(node, v)
        elif isinstance(node, ast.Name) and node.id == 'deepcopy':
            self._add(node, 'name', 'name', 'copy')
        elif isinstance(node, ast.Attribute) and node.attr == 'deepcopy':
            self._add(node, 'name', 'attr', 'copy')
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            if node.value is not None:
                none = isinstance(node.value, ast.Constant) and node.value.value is None
                self._add(node, 'assignment', 'value', '' if none else None)
        elif isinstance(node, ast.AugAssign):
            self._add(node, 'assignment.augmented', 'plain')
            if type(node.op) in _BINOP:
                self._add(node, 'operator', 'op', _BINOP[type(node.op)])
        elif isinstance(node, ast.UnaryOp):
            if isinstance(node.op, (ast.Not, ast.Invert)):
                self._add(node, 'operator.unary', 'operand')
            elif isinstance(node.op, ast.USub):
                self._add(node, 'operator', 'op', ast.UAdd)
            elif isinstance(node.op, ast.UAdd):
                self._add(node, 'operator', 'op', ast.USub)
        elif isinstance(node, ast.BinOp):
            if type(node.op) in _BINOP:
                self._add(node, 'operator', 'op', _BINOP[type(node.op)])
        elif isinstance(node, ast.BoolOp):
            for i in range(1, len(node.values)):
                self._add(node, 'operator', 'boolop', i)
        elif isinstance(node, ast.Compare):
            for i, o in enumerate(node.ops):
                if type(o) in _CMPOP:
                    self._add(node, 'operator', 'cmp', i, _CMPOP[type(o)])
                elif type(o) in _CMPKW:
                    self._add(node, 'keyword', 'cmp', i, _CMPKW[type(o)])
        elif isinstance(node, ast.Break):
            self._add(node, 'keyword', 'stmt', 'return')
        elif isinstance(node, ast.Continue):
            self._add(node, 'keyword', 'stmt', 'break')
        elif isinstance(node, ast.Call):
            self._call(node)
        elif isinstance(node, ast.Lambda):
            none = isinstance(node.body, ast.Constant) and node.body.value is None
            self._add(node, 'lambda', 'body', 0 if none else None)
        elif isinstance(node, ast.IfExp):
            self._add(node, 'if_expression', 'test', 'and')
            self._add(node, 'if_expression', 'test', 'or')
        elif isinstance(node, ast.Match) and len(node.cases) > 1:
            for i in range(len(node.cases)):
                self._add(node, 'match', 'case', i)

    def _strings(self, node, v) -> None:
        text = v if isinstance(v, str) else v.decode('latin-1')
        seen = {text}
        for op, new in (('string.wrap', 'XX' + text + 'XX'), ('string.lower', _case(text, str.lower)),
                        ('string.upper', _case(text, str.upper))):
            if new not in seen:
                seen.add(new)
                self._add(node, op, 'const', new if isinstance(v, str) else new.encode('latin-1'))

    def _call(self, node: ast.Call) -> None:
        args = sorted([('a', i, a) for i, a in enumerate(node.args)]
                      + [('k', i, k) for i, k in enumerate(node.keywords)],
                      key=lambda t: (t[2].lineno, t[2].col_offset))
        if isinstance(node.func, ast.Name) and node.func.id == 'dict':
            for kind, i, a in args:
                if kind != 'k' or a.arg is None:
                    break
                self._add(node, 'argument.keyword', 'kwname', i)
        for kind, i, a in args:
            star = isinstance(a, ast.Starred) or (kind == 'k' and a.arg is None)
            value = a.value if kind == 'k' else a
            if not star and not (isinstance(value, ast.Constant) and value.value is None):
                self._add(node, 'argument.removal', 'none', kind, i)
        if len(args) > 1:
            for kind, i, _ in args:
                self._add(node, 'argument.removal', 'drop', kind, i)
        f = node.func
        if isinstance(f, ast.Attribute):
            if f.attr in _STR_SWAP:
                self._add(node, 'string.method.swap', 'method', _STR_SWAP[f.attr])
            elif f.attr in ('split', 'rsplit'):
                if len(args) == 2 or any(k.arg == 'maxsplit' for k in node.keywords):
                    other = 'rsplit' if f.attr == 'split' else 'split'
                    self._add(node, 'string.method.swap', 'method', other)


def _fnmatch(name: str, pattern: str) -> bool:
    import fnmatch
    return fnmatch.fnmatchcase(name, pattern)


def _edit(target: ast.AST, edit: tuple) -> ast.AST:
    """Make one edit on target (changed in place); the node that takes target's place."""
    kind = edit[0]
    repl = target
    if kind == 'const':
        repl = ast.Constant(edit[1])
    elif kind == 'name':
        repl = ast.Name(edit[1], target.ctx)
    elif kind == 'attr':
        target.attr = edit[1]
    elif kind == 'value':
        target.value = ast.Constant(edit[1])
    elif kind == 'plain':
        repl = ast.Assign(targets=[target.target], value=target.value)
    elif kind == 'op':
        target.op = edit[1]()
    elif kind == 'operand':
        repl = target.operand
    elif kind == 'boolop':
        i, op = edit[1], target.op
        swapped = ast.Or() if isinstance(op, ast.And) else ast.And()
        left = target.values[0] if i == 1 else ast.BoolOp(op, target.values[:i])
        inner = ast.BoolOp(swapped, [left, target.values[i]])
        rest = target.values[i + 1:]
        repl = ast.BoolOp(op, [inner, *rest]) if rest else inner
    elif kind == 'cmp':
        target.ops[edit[1]] = edit[2]()
    elif kind == 'stmt':
        repl = ast.Return(None) if edit[1] == 'return' else ast.Break()
    elif kind == 'kwname':
        target.keywords[edit[1]].arg += 'XX'
    elif kind == 'none':
        if edit[1] == 'a':
            target.args[edit[2]] = ast.Constant(None)
        else:
            target.keywords[edit[2]].value = ast.Constant(None)
    elif kind == 'drop':
        if edit[1] == 'a':
            del target.args[edit[2]]
        else:
            del target.keywords[edit[2]]
    elif kind == 'method':
        target.func.attr = edit[1]
    elif kind == 'body':
        target.body = ast.Constant(edit[1])
    elif kind == 'test':
        lit = ast.Constant(edit[1] == 'or')
        target.test = ast.BoolOp(ast.And() if edit[1] == 'and' else ast.Or(), [target.test, lit])
    elif kind == 'case':
        del target.cases[edit[1]]
    else:  # pragma: no cover
        raise ValueError(f'unknown edit {edit}')
    if repl is not target:
        ast.copy_location(repl, target)
    return repl


def _apply(tree: ast.Module, node_index: int, edit: tuple) -> ast.Module:
    """A copy of tree with one edit made."""
    new_tree = copy.deepcopy(tree)
    target = list(ast.walk(new_tree))[node_index]
    repl = _edit(target, edit)
    if repl is not target:
        _replace(new_tree, target, repl)
    return ast.fix_missing_locations(new_tree)


def _replace(tree: ast.AST, old: ast.AST, new: ast.AST) -> None:
    for parent in ast.walk(tree):
        for name, value in ast.iter_fields(parent):
            if value is old:
                setattr(parent, name, new)
                return
            if isinstance(value, list):
                for i, v in enumerate(value):
                    if v is old:
                        value[i] = new
                        return
    raise RuntimeError('node not found')  # pragma: no cover


@dataclass
class Snapshot:
    """One target's module as read once: every run of the target (clean ones included) uses it."""

    source: str
    tree: ast.Module
    mutants: list[Mutant]


def generate(target: Target) -> tuple[ast.Module, list[Mutant]]:
    """The module's ast and its mutants (generated, then FIXED), each with a stable key."""
    snap = snapshot(target)
    return snap.tree, snap.mutants


def snapshot(target: Target, source: str | None = None) -> Snapshot:
    """Read the module once (or take `source`) and list its mutants."""
    source = (ROOT / target.source).read_text() if source is None else source
    gen = _Generator(source, target.functions)
    out: list[Mutant] = []
    seen: dict[str, int] = {}
    for node_index, qual, op, edit, in_sig, fn_line in gen.run():
        node = gen.nodes[node_index]
        b, a = ast.unparse(node), ast.unparse(_edit(copy.deepcopy(node), edit))
        if b == a:
            continue
        base = f'{target.source}::{qual}::{op}::{_short(b, 60)} => {_short(a, 60)}'
        seen[base] = seen.get(base, 0) + 1
        key = base if seen[base] == 1 else f'{base} #{seen[base]}'
        out.append(Mutant(target.name, len(out), target.source, node.lineno, node.col_offset, qual, op,
                          _short(b), _short(a), key, node=node_index, edit=edit, in_signature=in_sig,
                          fn_line=fn_line))
    for fx in FIXED:
        if fx['target'] != target.name:
            continue
        count = source.count(fx['old'])
        line = source[:source.find(fx['old'])].count('\n') + 1 if count else 0
        out.append(Mutant(target.name, len(out), target.source, line, 0, '(fixed)', 'fixed', fx['old'],
                          fx['new'], f"{target.source}::(fixed)::{fx['key']}", fixed=True,
                          patch=(fx['old'], fx['new'], count)))
    return Snapshot(source, gen.tree, out)


# ---------------------------------------------------------------------------------------------
# The equivalent list

def read_equivalents(path: Path = EQUIVALENT_FILE) -> dict[str, str]:
    """Key -> reason, from the file's lines 'key | reason' (# comments, blank lines ignored).

    A key is printed by --list and in the survivors' report: path::function::operator::before => after.
    """
    out: dict[str, str] = {}
    if not path.exists():
        return out
    for n, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith('#'):
            continue
        if ' | ' not in line:
            raise SystemExit(f'{path}:{n}: expected "key | reason", got {raw!r}')
        key, reason = (s.strip() for s in line.rsplit(' | ', 1))
        if not reason:
            raise SystemExit(f'{path}:{n}: an equivalent mutant needs its reason')
        out[key] = reason
    return out


# ---------------------------------------------------------------------------------------------
# Running
#
# Per target: (1) a clean run in a forked child that imports everything afresh and records, per
# test, which functions of the module it calls (and which run while importing and collecting);
# (2) this process collects the tests once (pytest --collect-only): the module and its tests are
# imported here; (3) one forked child per mutant. A mutant of a function that ran only inside
# tests swaps that function's code object in place (every reference to it, from-imports, bound
# methods, properties and caches included, then runs the mutant: mutmut's model, without
# trampolines); a mutant of a function that ran at import time, of a default value, or a FIXED
# patch imports the whole tree afresh with the mutated module instead (slower, and exact).

_COLLECT = '<collect>'


class _MutantFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Serves one module from a code object instead of its file (the working tree is untouched)."""

    def __init__(self, name: str, path: str, code):
        self.name, self.path, self.code = name, path, code

    def find_spec(self, fullname, path=None, target=None):
        if fullname != self.name:
            return None
        return importlib.util.spec_from_loader(fullname, self, origin=self.path)

    def create_module(self, spec):
        return None

    def exec_module(self, module):
        module.__file__ = self.path
        exec(self.code, module.__dict__)  # noqa: S102


class _Recorder:
    """pytest plugin in each child: the first failing test, per-test durations and the test order."""

    def __init__(self, order: dict[str, float] | None = None, trace: str | None = None,
                 marks: int | None = None):
        self.order = order
        self.marks = marks  # a pipe: each test's nodeid as it starts (the parent names a hang's test)
        self.failed = ''
        self.durations: dict[str, float] = {}
        self.current = _COLLECT
        self.calls: dict[str, set[str]] = {}
        self.trace = trace

    def pytest_collection_modifyitems(self, session, config, items):
        if self.order:
            # Recent killers first, then fastest first (new tests before all): -x stops soon.
            items.sort(key=lambda it: self.order.get(it.nodeid, -1.0))

    def pytest_runtest_logstart(self, nodeid, location):
        self.current = nodeid
        if self.marks is not None:
            os.write(self.marks, (json.dumps({'start': nodeid}) + '\n').encode())

    def pytest_runtest_logfinish(self, nodeid, location):
        self.current = _COLLECT

    def pytest_runtest_logreport(self, report):
        self.durations[report.nodeid] = self.durations.get(report.nodeid, 0.0) + report.duration
        if report.failed and not self.failed:
            self.failed = report.nodeid

    def pytest_collectreport(self, report):
        if report.failed and not self.failed:
            self.failed = f'collecting {report.nodeid}'

    def tracer(self, frame, event, arg):
        """sys.settrace function: notes calls of the traced file's functions, traces no lines."""
        code = frame.f_code
        if code.co_filename == self.trace:
            self.calls.setdefault(self.current, set()).add(code.co_qualname.split('.<locals>')[0])
        return None


def _module_name(source: str) -> str:
    return source[:-3].replace('/', '.')


def _from_tree(mod) -> bool:
    f = getattr(mod, '__file__', None)
    if not f:
        return False
    try:
        rel = Path(f).resolve().relative_to(ROOT)
    except (OSError, ValueError):
        return False
    return rel.parts[0] in ('dhc_ros', 'test')  # not .venv: numpy and friends stay loaded


def _forget_tree() -> None:
    gc.unfreeze()
    for name in [m for m, mod in sys.modules.items() if _from_tree(mod)]:
        del sys.modules[name]


def _hypothesis_profile() -> None:
    """Hypothesis for the children: reproducible and quick.

    No example database (nothing is written), fixed seeds, no shrinking (a failure is all a mutant
    needs), no deadline (timing is not behaviour).
    """
    import hypothesis
    hypothesis.settings.register_profile(
        'dhc-mutation', database=None, derandomize=True, deadline=None, print_blob=False,
        phases=[hypothesis.Phase.explicit, hypothesis.Phase.reuse, hypothesis.Phase.generate])
    hypothesis.settings.load_profile('dhc-mutation')


def _pytest_args(tests: list[str], *extra: str) -> list[str]:
    return [*tests, '-q', '--rootdir', str(ROOT), '-c', str(ROOT / 'pytest.ini'),
            *(a for p in PYTEST_PLUGINS for a in ('-p', p)), *PYTEST_ARGS, *extra]


def _code_objects(code):
    yield code
    for c in code.co_consts:
        if hasattr(c, 'co_code'):
            yield from _code_objects(c)


def _swap(target: Target, m: Mutant, code) -> None:
    """Give the module's function m.function the mutant's code object (in place)."""
    mod = sys.modules[_module_name(target.source)]
    obj = mod
    for part in m.function.split('.'):
        obj = inspect_getattr(obj, part)
    funcs = [obj.fget, obj.fset, obj.fdel] if isinstance(obj, property) else [obj]
    funcs = [getattr(getattr(f, '__func__', f), '__wrapped__', getattr(f, '__func__', f)) for f in funcs if f]
    line = m.fn_line
    orig = [f for f in funcs if f.__code__.co_firstlineno == line]
    new = [c for c in _code_objects(code) if c.co_qualname == m.function and c.co_firstlineno == line]
    if len(orig) != 1 or len(new) != 1:
        raise LookupError(f'{m.function} (line {line}) not found once')
    orig[0].__code__ = new[0]
    for f in vars(mod).values():  # caches must not answer from the original's results
        if callable(getattr(f, 'cache_clear', None)) and getattr(f, '__module__', '') == mod.__name__:
            f.cache_clear()


def inspect_getattr(obj, name):
    """obj.name without running descriptors (a property stays a property)."""
    if isinstance(obj, type):
        for klass in obj.__mro__:
            if name in vars(klass):
                return vars(klass)[name]
    return getattr(obj, name)


def _run_child(result_fd: int, body, log: str | None = None) -> None:
    """The shell of a forked child: body()'s result to result_fd as JSON, then exit without cleanup.

    The child gets its own process group and its output goes to `log` (default nowhere); an
    exception is reported as a runner error (rc -1) for the parent to decide on.
    """
    status = 3
    try:
        os.setpgid(0, 0)
        fd = os.open(log or os.devnull, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.write(result_fd, json.dumps(body()).encode())
        status = 0
    except BaseException as exc:  # noqa: BLE001 (report anything, the parent decides)
        try:
            os.write(result_fd, json.dumps({'rc': -1, 'failed': f'runner error: {exc!r}'}).encode())
        except OSError:
            pass
    finally:
        os._exit(status)


def _child(target: Target, tests: list[str], code, m: Mutant | None, fresh: bool, order, result_fd: int,
           trace: bool = False, log: str | None = None) -> None:
    """In a forked child: apply the mutant (none: the original), run the tests, report, exit."""
    def body() -> dict:
        nonlocal fresh
        if code is not None and not fresh:
            try:
                _swap(target, m, code)
            except (LookupError, ValueError, AttributeError):
                fresh = True  # e.g. the closure changed: import the mutant instead
        if fresh:
            _forget_tree()
            if code is not None:
                sys.meta_path.insert(0, _MutantFinder(_module_name(target.source), str(ROOT / target.source),
                                                      code))
        import pytest
        _hypothesis_profile()
        rec = _Recorder(order, str(ROOT / target.source) if trace else None, marks=result_fd)
        if trace:
            import threading
            threading.settrace(rec.tracer)
            sys.settrace(rec.tracer)
        rc = int(pytest.main(_pytest_args(tests, '-x'), plugins=[rec]))
        sys.settrace(None)
        calls = {k: sorted(v) for k, v in rec.calls.items()}
        return {'rc': rc, 'failed': rec.failed, 'durations': rec.durations, 'calls': calls}

    _run_child(result_fd, body, log)


@dataclass
class _Job:
    mutant: Mutant | None
    pid: int
    fd: int
    start: float
    data: bytes = b''
    seen: int = 0  # how much of data _current has read
    test: str = ''  # the test the child runs now (its last 'start' mark)
    since: float = 0.0  # when that mark arrived


def _current(job: _Job) -> None:
    """Note the test the child has started last (the marks it writes before each test)."""
    end = job.data.rfind(b'\n')
    if end < job.seen:
        return
    for line in job.data[job.seen:end].splitlines():
        if line.startswith(b'{"start"'):
            try:
                job.test, job.since = json.loads(line)['start'], time.monotonic()
            except (json.JSONDecodeError, KeyError):
                pass
    job.seen = end + 1


def _spawn(*child_args, **child_kw) -> tuple[int, int]:
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        _child(*child_args, result_fd=w, **child_kw)
    try:
        os.setpgid(pid, pid)  # also here, so that a timeout can never miss the group
    except OSError:
        pass
    os.close(w)
    os.set_blocking(r, False)
    return pid, r


def _read(job: _Job) -> None:
    while True:
        try:
            chunk = os.read(job.fd, 1 << 16)
        except BlockingIOError:
            return
        if not chunk:
            return
        job.data += chunk


def _finish(job: _Job) -> dict:
    """The child's result (its last line), with 'started': the last test it began."""
    _read(job)
    os.close(job.fd)
    out: dict = {}
    started = ''
    for line in job.data.decode(errors='replace').splitlines():
        try:
            msg = json.loads(line)
        except json.JSONDecodeError:
            continue
        if 'start' in msg:
            started = msg['start']
        else:
            out = msg
    out['started'] = started
    return out


def _run_one(target: Target, tests: list[str], fresh: bool, order=None, trace=False, log=None, code=None):
    """The unmutated module's tests in a forked child (fresh: from `code`): (result, seconds)."""
    t0 = time.monotonic()
    pid, fd = _spawn(target, tests, code, None, fresh, order, trace=trace, log=log)
    job = _Job(None, pid, fd, t0)
    while True:
        _read(job)
        done, _ = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        time.sleep(0.02)
    return _finish(job), time.monotonic() - t0


def _code(target: Target, snap: Snapshot, m: Mutant):
    path = str(ROOT / target.source)
    if m.fixed:
        old, new, count = m.patch
        if count != 1:
            return None
        return compile(snap.source.replace(old, new), path, 'exec', dont_inherit=True)
    return compile(_apply(snap.tree, m.node, m.edit), path, 'exec', dont_inherit=True)


def run_mutants(target: Target, snap: Snapshot, mutants: list[Mutant], spawn, durations: dict[str, float],
                kills: dict[str, int], jobs: int, timeout: float, progress,
                misfits: list | None = None, factor: float = 3.0) -> None:
    """Run the mutants, at most `jobs` children at a time; sets status, killer and seconds.

    spawn(mutant, code, order) forks the child that runs it. kills counts the tests that killed
    mutants (they run first from then on). A mutant whose code swap does not fit (the child says
    rc -2) goes to misfits, to be run by importing it afresh.
    """
    pending = list(mutants)
    running: list[_Job] = []
    hangs: dict[str, int] = {}
    while pending or running:
        while pending and len(running) < jobs:
            m = pending.pop(0)
            try:
                code = _code(target, snap, m)
            except (SyntaxError, ValueError, TypeError) as exc:
                m.status, m.killer = 'killed', f'does not compile: {exc}'
                progress(m)
                continue
            if code is None:
                m.status = 'error'
                m.killer = 'the FIXED patch does not apply (its text is not once in the module)'
                progress(m)
                continue
            # Tests that killed mutants before come first (most kills first), then the fastest; a test
            # that hung on a mutant (timed out), all its parameters, comes last, so that a quicker
            # one gets the next.
            order = {t: (-1e9 * kills[t] if t in kills else d) + 1e9 * hangs.get(t.split('[')[0], 0)
                     for t, d in durations.items()}
            pid, fd = spawn(m, code, order)
            running.append(_Job(m, pid, fd, time.monotonic()))
        time.sleep(0.002)
        for job in list(running):
            _read(job)
            done, status = os.waitpid(job.pid, os.WNOHANG)
            elapsed = time.monotonic() - job.start
            m = job.mutant
            # A hang is caught in the test it happens in: one test running far longer than it did
            # on the original (timeout_factor x its time + 10 s), or the whole run past `timeout`.
            _current(job)
            stuck = bool(job.test) and job.test in durations and \
                time.monotonic() - job.since > factor * durations[job.test] + 10.0
            if not done and (elapsed > timeout or stuck):
                try:
                    os.killpg(job.pid, signal.SIGKILL)  # the child's own group: it and what it started
                except ProcessLookupError:
                    pass
                os.waitpid(job.pid, 0)
                hung = _finish(job).get('started', '')
                if hung:
                    hangs[hung.split('[')[0]] = hangs.get(hung.split('[')[0], 0) + 1
                m.status, m.seconds = 'timeout', elapsed
                m.killer = (f'{job.test} ran over {factor:g} x its clean time + 10 s'
                            if stuck and elapsed <= timeout
                            else f'no result within {timeout:.0f} s (in {hung or "collection"})')
            elif done:
                res = _finish(job)
                rc = res.get('rc')
                m.seconds = elapsed
                if rc == -2 and misfits is not None:
                    misfits.append(m)
                    running.remove(job)
                    continue
                if rc == 0:
                    m.status = 'survived'
                elif rc in (1, 2, 3, 4):  # tests failed / interrupted / internal error / usage
                    m.status, m.killer = 'killed', res.get('failed') or f'pytest exit {rc}'
                    if m.killer in durations:
                        kills[m.killer] = kills.get(m.killer, 0) + 1
                elif rc == 5:
                    m.status, m.killer = 'error', 'no tests collected'
                else:
                    m.status, m.killer = 'killed', res.get('failed') or f'child died (status {status})'
            else:
                continue
            running.remove(job)
            progress(m)


# -- the fork server: one pytest session per target in this process, one forked child per mutant
# that runs the collected tests (no pytest start-up, no collection in the children).

def _serve_child(target: Target, session, m: Mutant | None, code, order, result_fd: int) -> None:
    """In a child forked in the session: swap the mutant in, run the tests in order, stop at a failure."""
    def body() -> dict:
        if code is not None:
            try:
                _swap(target, m, code)
            except (LookupError, ValueError, AttributeError):
                return {'rc': -2}  # the closure changed: run it afresh instead
        rec = _Recorder(None, marks=result_fd)
        session.config.pluginmanager.register(rec, 'dhc-mutation-recorder')
        items = sorted(session.items, key=lambda it: order.get(it.nodeid, -1.0))
        for i, item in enumerate(items):
            nextitem = items[i + 1] if i + 1 < len(items) else None
            item.config.hook.pytest_runtest_protocol(item=item, nextitem=nextitem)
            if rec.failed:
                break
        return {'rc': 1 if rec.failed else 0, 'failed': rec.failed, 'durations': rec.durations}

    _run_child(result_fd, body)


def _fork_in_session(target: Target, session):
    def spawn(m, code, order):
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(r)
            _serve_child(target, session, m, code, order, w)
        try:
            os.setpgid(pid, pid)
        except OSError:
            pass
        os.close(w)
        os.set_blocking(r, False)
        return pid, r
    return spawn


def serve(target: Target, snap: Snapshot, tests: list[str], work) -> str:
    """Collect the tests once in a pytest session here, then run work(spawn, session) instead of the tests.

    The session imports the snapshot's module. Returns '' or why the session failed.

    spawn(m, code, order) forks a child that runs the collected tests on mutant m (code None:
    the original).
    """
    import pytest

    class Server:
        error = ''

        @pytest.hookimpl(tryfirst=True)
        def pytest_runtestloop(self, session):
            if session.testsfailed:
                self.error = f'{session.testsfailed} errors while collecting {tests}'
                return True
            self.error = work(_fork_in_session(target, session), session) or ''
            return True

    _hypothesis_profile()
    base = compile(snap.tree, str(ROOT / target.source), 'exec', dont_inherit=True)
    finder = _MutantFinder(_module_name(target.source), str(ROOT / target.source), base)
    server = Server()
    sys.meta_path.insert(0, finder)
    out, err = sys.stdout, sys.stderr
    null = open(os.devnull, 'w')  # noqa: SIM115 (closed below)
    sys.stdout = sys.stderr = null
    try:
        rc = int(pytest.main(_pytest_args(tests, '--capture=no'), plugins=[server]))
    finally:
        sys.stdout, sys.stderr = out, err
        null.close()
        sys.meta_path.remove(finder)
    if server.error:
        return server.error
    return '' if rc == 0 else f'the pytest session for {tests} ended with exit status {rc}'


def _digest_text(text: str) -> str:
    import hashlib
    return hashlib.sha256(text.encode()).hexdigest()


def _digest(rel: str) -> str:
    try:
        return _digest_text((ROOT / rel).read_text())
    except OSError:
        return ''


def _tests(target: Target) -> list[str]:
    out: list[str] = []
    for pattern in target.tests:
        for p in sorted(glob.glob(str(ROOT / pattern))):
            rel = os.path.relpath(p, ROOT)
            if rel not in out:
                out.append(rel)
    return out


def _warm_up() -> None:
    """Import the third-party packages the tests use (once, for every child), nothing from the tree."""
    import hypothesis  # noqa: F401
    import numpy  # noqa: F401
    import pytest  # noqa: F401
    for name in (*PYTEST_PLUGINS, 'cv2', 'scipy', 'skimage', 'yaml', 'rclpy'):
        try:
            importlib.import_module(name)
        except Exception:  # noqa: BLE001, S110 (warming only: the children report real failures)
            pass
    _forget_tree()


def prepare(target: Target, snap: Snapshot) -> tuple[list[str], dict, set[str], float] | str:
    """The clean run of one target, in a child that imports everything afresh (the snapshot's module).

    Returns (tests, per-test durations, functions run while importing and collecting, seconds), or
    why the target cannot be run.
    """
    tests = _tests(target)
    _forget_tree()
    base = compile(snap.tree, str(ROOT / target.source), 'exec', dont_inherit=True)
    res, secs = _run_one(target, tests, fresh=True, trace=True, code=base)
    if res.get('rc') != 0:
        return f'the clean run of {tests} fails ({res.get("failed")}): fix the tests first'
    return tests, res.get('durations', {}), set(res.get('calls', {}).get(_COLLECT, ())), secs


def _wait(job: _Job) -> dict:
    while True:
        _read(job)
        done, _ = os.waitpid(job.pid, os.WNOHANG)
        if done:
            return _finish(job)
        time.sleep(0.01)


def _say(*args) -> None:
    print(*args, file=sys.__stdout__, flush=True)  # also while a session has sys.stdout


def compare_with_mutmut(targets) -> int:
    """Check the operators against mutmut's own generator: the mutants per line must agree.

    Needs mutmut (pip install mutmut==3.10.0, in a scratch environment: it is not a dependency).
    mutmut leaves decorated functions out (its trampolines cannot wrap them); so does the
    comparison, for mutmut's count.
    """
    import collections
    import tempfile

    import libcst
    from mutmut.mutation.file_mutation import create_mutations
    # mutmut reads its configuration from setup.cfg in the working directory: give it a neutral one.
    scratch = tempfile.mkdtemp(prefix='dhc-mutmut-')
    Path(scratch, 'setup.cfg').write_text('[mutmut]\nsource_paths=dhc_ros\n')
    os.chdir(scratch)
    bad = 0
    for t in targets:
        code = (ROOT / t.source).read_text()
        _, muts, _, _ = create_mutations(t.source, code)
        theirs = collections.Counter(m.source_span.start_line for m in muts
                                     if isinstance(m.contained_by_top_level_function, libcst.FunctionDef))
        decorated = set()
        for stmt in ast.parse(code).body:
            for fn, qual in ([(stmt, stmt.name)] if isinstance(stmt, ast.FunctionDef) else
                             [(f, f'{stmt.name}.{f.name}') for f in stmt.body
                              if isinstance(f, ast.FunctionDef)]
                             if isinstance(stmt, ast.ClassDef) else []):
                plain = len(fn.decorator_list) == 1 and isinstance(fn.decorator_list[0], ast.Name) \
                    and fn.decorator_list[0].id in ('staticmethod', 'classmethod')
                if fn.decorator_list and not plain:
                    decorated.add(qual)
        whole = Target(t.name, t.source, t.tests)
        ours = collections.Counter(m.line for m in generate(whole)[1]
                                   if not m.fixed and m.function not in decorated)
        lines = sorted(ln for ln in set(theirs) | set(ours) if theirs[ln] != ours[ln])
        bad += len(lines)
        print(f'{t.name}: mutmut {sum(theirs.values())}, here {sum(ours.values())} (decorated functions '
              f'left out: {", ".join(sorted(decorated)) or "none"}); lines that differ: {len(lines)}')
        for ln in lines:
            text = code.splitlines()[ln - 1].strip()
            print(f'  {t.source}:{ln}: mutmut {theirs[ln]}, here {ours[ln]}: {text}')
    return 1 if bad else 0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('targets', nargs='*', help=f'targets (default: all): {[t.name for t in TARGETS]}')
    parser.add_argument('--jobs', '-j', type=int, default=os.cpu_count() or 1, help='mutants run at once')
    parser.add_argument('--list', action='store_true', help='print the mutants and their keys, run nothing')
    parser.add_argument('--json', help='write every mutant and its result to this file')
    parser.add_argument('--timeout-factor', type=float, default=3.0,
                        help='a mutant times out after factor x the clean run + 10 s, or one test '
                             'after factor x its clean time + 10 s')
    parser.add_argument('--no-targets', action='store_true',
                        help='report the scores only: exit 0 unless a run fails')
    parser.add_argument('--show-killed', action='store_true',
                        help='also list the killed mutants and the test that killed each')
    parser.add_argument('--compare-mutmut', action='store_true',
                        help="compare the mutants with mutmut's own generator (needs mutmut installed)")
    return parser


def run_target(t: Target, equivalents: dict[str, str], jobs: int, timeout_factor: float):
    """All mutants of one target: (mutants, seconds, files changed meanwhile), or why it cannot run."""
    # Read now (not at the start): a target edited while an earlier one ran is taken as it is.
    snap = snapshot(t)
    mutants = snap.mutants
    for m in mutants:
        m.equivalent = equivalents.get(m.key, '')
    watched = [t.source, *_tests(t)]
    before = {f: _digest(f) for f in watched}
    before[t.source] = _digest_text(snap.source)  # the mutants' source, not a later edit
    prep = prepare(t, snap)
    if isinstance(prep, str):
        return prep
    tests, durations, at_import, secs = prep
    for m in mutants:
        m.fresh = m.fixed or m.in_signature or m.function in at_import
    t0 = time.monotonic()
    count, kills, misfits, timeout = [0], {}, [], [0.0]

    def progress(m):
        count[0] += 1
        if m.status == 'survived' or count[0] % 50 == 0 or count[0] == len(mutants):
            mark = 'SURVIVED ' if m.status == 'survived' else ''
            _say(f'  [{count[0]}/{len(mutants)}] {mark}{m.where} {m.op}: {m.before} => {m.after}')

    def work(spawn, session):
        gc.collect()
        gc.freeze()  # the children's collections skip what is here (and do not copy it)
        start = time.monotonic()
        res = _wait(_Job(None, *spawn(None, None, durations), start))  # the original, fastest first
        if res.get('rc') != 0:
            return f'the tests fail when run fastest first in a forked child ({res.get("failed")})'
        timeout[0] = timeout_factor * max(secs, time.monotonic() - start) + 10.0
        _say(f'== {t.name}: {len(mutants)} mutants of {t.source}, tests {" ".join(tests)} (timeout '
             f'{timeout[0]:.0f} s; run at import: {", ".join(sorted(at_import)) or "nothing"})')
        run_mutants(t, snap, [m for m in mutants if not m.fresh], spawn, durations, kills, max(1, jobs),
                    timeout[0], progress, misfits, timeout_factor)
        return ''

    error = serve(t, snap, tests, work)
    if error:
        _forget_tree()
        return error
    # The rest (run at import, defaults, FIXED, and swaps that did not fit) import the mutant afresh.
    fresh = [m for m in mutants if m.fresh] + misfits
    for m in misfits:
        m.fresh = True

    def spawn_fresh(m, code, order):
        return _spawn(t, tests, code, m, True, order)

    run_mutants(t, snap, fresh, spawn_fresh, durations, kills, max(1, jobs), timeout[0], progress,
                factor=timeout_factor)
    _forget_tree()
    # Edited meanwhile (by someone else)? Then the kills of this target may be the edit's.
    moved = [f for f in watched if _digest(f) != before[f]]
    if moved:
        _say(f'  WARNING: changed while {t.name} ran: {", ".join(moved)}: run {t.name} again')
    return mutants, time.monotonic() - t0, moved


def report(summary, changed: dict[str, list[str]], show_killed: bool) -> bool:
    """Print the survivors and the scores; whether every target, FIXED mutant and the list pass."""
    all_mutants = [m for _, mutants, _ in summary for m in mutants]
    print('\n== survivors (not listed as equivalent)')
    for m in all_mutants:
        if m.status in ('survived', 'error') and not m.equivalent:
            tag = 'FIXED MUTANT SURVIVED: ' if m.fixed else ''
            print(f'  {tag}{m.where}  [{m.function}] {m.op}: {m.before}  =>  {m.after}'
                  f'{"  (" + m.killer + ")" if m.status == "error" else ""}\n      key: {m.key}')
    stale = [m for m in all_mutants if m.equivalent and m.status != 'survived']
    if stale:
        print('\n== listed as equivalent but killed (remove them from tools/mutation-equivalent.txt)')
        for m in stale:
            print(f'  {m.where}  {m.key}  (killed by {m.killer})')
    if show_killed:
        print('\n== killed')
        for m in all_mutants:
            if m.status in ('killed', 'timeout'):
                print(f'  {m.where} {m.op}: {m.before} => {m.after}   by {m.killer} ({m.seconds:.1f} s)')
    print(f'\n== scores (mutmut {MUTMUT_VERSION} default operators; killed includes timeouts)')
    print(f'  {"target":16} {"mutants":>7} {"killed":>7} {"timeout":>7} {"survived":>8} {"equiv.":>6} '
          f'{"score":>7} {"needed":>6} {"time":>7}')
    ok, n_all, n_equiv = True, 0, 0
    for t, mutants, secs in summary:
        gen = [m for m in mutants if not m.fixed]
        killed = sum(m.status == 'killed' for m in gen)
        timeouts = sum(m.status == 'timeout' for m in gen)
        equiv = sum(bool(m.equivalent) and m.status == 'survived' for m in gen)
        survived = sum(m.status in ('survived', 'error') for m in gen) - equiv
        score = (killed + timeouts) / (len(gen) - equiv) if len(gen) > equiv else 1.0
        n_all += len(gen)
        n_equiv += sum(bool(m.equivalent) for m in gen)  # every listed one counts toward the 10 %
        meets = score >= t.required - 1e-12 and t.name not in changed
        ok &= meets
        print(f'  {t.name:16} {len(gen):7d} {killed:7d} {timeouts:7d} {survived:8d} {equiv:6d} '
              f'{100 * score:6.1f}% {100 * t.required:5.0f}% {secs:6.0f}s'
              f'{"  CHANGED DURING THE RUN" if t.name in changed else "" if meets else "  BELOW"}')
    fixed = [m for m in all_mutants if m.fixed]
    fixed_ok = all(m.status in ('killed', 'timeout') for m in fixed)
    print(f'  FIXED mutants killed: {sum(m.status in ("killed", "timeout") for m in fixed)}/{len(fixed)}'
          f'{"" if fixed_ok else "  (a FIXED mutant must always die)"}')
    share = n_equiv / n_all if n_all else 0.0
    print(f'  listed as equivalent (tools/mutation-equivalent.txt): {n_equiv} of {n_all} mutants = '
          f'{100 * share:.1f} % (at most 10 %)')
    return ok and fixed_ok and share <= 0.10 and not stale


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    names = {t.name: t for t in TARGETS}
    unknown = [n for n in args.targets if n not in names]
    if unknown:
        parser.error(f'unknown targets {unknown}; choose from {list(names)}')
    targets = [names[n] for n in args.targets] if args.targets else list(TARGETS)
    os.chdir(ROOT)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['PYTEST_DISABLE_PLUGIN_AUTOLOAD'] = '1'  # scanning entry points costs 0.1 s a mutant
    equivalents = read_equivalents()
    if args.compare_mutmut:
        return compare_with_mutmut(targets)
    if args.list:
        total = 0
        for t in targets:
            for m in snapshot(t).mutants:
                flag = ' [equivalent]' if m.key in equivalents else (' [fixed]' if m.fixed else '')
                print(f'{m.where}  {m.op}: {m.before}  =>  {m.after}{flag}\n    key: {m.key}')
                total += 1
        print(f'{total} mutants')
        return 0

    _warm_up()
    t_start = time.monotonic()
    summary, failed, changed = [], [], {}
    for t in targets:
        out = run_target(t, equivalents, args.jobs, args.timeout_factor)
        if isinstance(out, str):
            print(f'{t.name}: {out}', flush=True)
            failed.append(t.name)
            continue
        mutants, secs, moved = out
        if moved:
            changed[t.name] = moved
        summary.append((t, mutants, secs))
    ok = report(summary, changed, args.show_killed)
    print(f'  total time {time.monotonic() - t_start:.0f} s with {args.jobs} job(s)')
    if args.json:
        rows = [{k: v for k, v in asdict(m).items() if k not in ('edit', 'patch')}
                for _, mutants, _ in summary for m in mutants]
        Path(args.json).write_text(json.dumps(rows, indent=1))
    if failed:
        return 2
    return 0 if ok or args.no_targets else 1


if __name__ == '__main__':
    sys.exit(main())
