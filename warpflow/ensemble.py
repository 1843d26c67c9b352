"""Ensembles: a design over scene keys, one complete scene per member, and the runner.

    warpflow ensemble SCENE.toml -o OUTDIR --vary physics.basal_friction_angle=10:25:16
    warpflow ensemble SCENE.toml -o OUTDIR --design lhs --samples 32 --seed 1 \\
        --vary "physics.basal_friction_angle=uniform(10,25)" --vary "release.volume=normal(3e7,3e6,2e7,4e7)"

From Python a study reads top to bottom (docs/ENSEMBLES.md):

    base = load_scene("slope.toml")
    factors = [parse_vary("physics.basal_friction_angle=10:25:16", base)]
    design = make_design(factors, "grid")
    members = build_members(base, design, "study/")
    prepare_ensemble_dir("study/", design, members)
    results = run_ensemble(members, workers=2)
    aggregate("study/")                                # warpflow.aggregate

``--vary KEY=SPEC``: KEY is any scene key, as for ``--set``. SPEC is

* a list ``a,b,c`` (any type; items of a list-valued key in brackets: ``[0.5,1],[1,2]``);
* a range ``lo:hi:n``: n >= 2 evenly spaced values from lo to hi, both included (numeric keys);
* a distribution for the ``lhs`` and ``sobol`` designs: ``uniform(lo,hi)``,
  ``loguniform(lo,hi)`` (0 < lo), ``normal(mu,sigma)`` or ``normal(mu,sigma,lo,hi)`` (truncated
  to [lo, hi]) (numeric keys; an integer key takes the rounded value).

Designs: ``grid`` is the product of the factors' levels (lists and ranges only); ``lhs`` (Latin
hypercube) and ``sobol`` (Sobol' points with a random digital shift) draw ``--samples`` points in
the unit cube, mapped to each factor by its inverse distribution (a list or range in such a
design is a discrete uniform choice among its levels). Both are reproducible with ``--seed``.

Directory layout: ``OUTDIR/design.csv`` and ``design.json`` (the design), ``members/mNNNN/``
(``scene.toml``, the complete scene: ``warpflow run OUTDIR/members/m0003/scene.toml -o X`` reruns
that member alone; then ``summary.json``, written last, and the maps; ``error.txt`` if it
failed), ``report.json`` (what happened to each member) and ``aggregate/`` (warpflow.aggregate).

Execution goes through `run_batch`, the single entry point for a group of members on one grid
(serially in this process, or as one Dask task per batch with ``workers`` / ``scheduler``); the
members of a batch that differ only in physics parameters, release and run length are stepped
together in the same kernel launches (`warpflow.batched`, docs/ENSEMBLES.md "Batched members").
Dask is optional and imported only inside `run_ensemble`: ``import warpflow.ensemble`` does not
load it.
"""

from __future__ import annotations

import csv
import functools
import io
import json
import math
import os
import re
import statistics
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .scene import MapKind, Scene, SceneError, parameter, parse_scene

__all__ = [
    "DESIGNS", "DISTRIBUTIONS", "SOBOL_MAX_DIMENSION", "EnsembleError", "Factor", "Design", "Member",
    "parse_vary", "make_design", "latin_hypercube", "sobol_points", "centered_l2_discrepancy",
    "build_members", "prepare_ensemble_dir", "member_complete", "run_member", "run_batch", "plan_batches",
    "run_ensemble", "write_report", "read_design", "member_name",
]

DESIGNS = ("grid", "lhs", "sobol")
DISTRIBUTIONS = ("uniform", "loguniform", "normal")
DEFAULT_MAPS = (MapKind.DEPOSIT_DEPTH, MapKind.MAX_DEPTH, MapKind.MAX_SPEED, MapKind.ARRIVAL_TIME)
DEFAULT_SEED = 0
MEMBERS_DIR = "members"
DESIGN_FORMAT = 1

_SPEC_HELP = ("a list a,b,c; a range lo:hi:n (n >= 2 values, both ends included); or, for --design lhs or "
              "sobol, uniform(lo,hi), loguniform(lo,hi), normal(mu,sigma) or normal(mu,sigma,lo,hi)")


class EnsembleError(ValueError):
    """A user error of an ensemble (bad option combination, an output directory holding another
    design, an unreachable scheduler); one paragraph naming what and what is allowed."""


# --------------------------------------------------------------------------------------------
# Factors: --vary KEY=SPEC
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Factor:
    """One varied scene key. ``levels`` are the override texts of a list or range; a
    distribution has ``distribution`` and its numeric ``arguments`` instead."""

    key: str
    spec: str
    levels: tuple[str, ...] = ()
    distribution: str = ""
    arguments: tuple[float, ...] = ()
    integer: bool = False

    @property
    def is_distribution(self) -> bool:
        return bool(self.distribution)

    def text_at(self, u: float) -> str:
        """The override text of the point ``u`` in [0, 1) of this factor's unit interval."""
        if not self.is_distribution:
            k = len(self.levels)
            return self.levels[min(int(u * k), k - 1)]
        a = self.arguments
        if self.distribution == "uniform":
            value = a[0] + u * (a[1] - a[0])
        elif self.distribution == "loguniform":
            value = math.exp(math.log(a[0]) + u * (math.log(a[1]) - math.log(a[0])))
        else:  # truncated normal by its inverse CDF: p = Phi(lo) + u (Phi(hi) - Phi(lo))
            normal = statistics.NormalDist(a[0], a[1])
            lo, hi = (a[2], a[3]) if len(a) == 4 else (-math.inf, math.inf)
            p_lo = normal.cdf(lo) if math.isfinite(lo) else 0.0
            p_hi = normal.cdf(hi) if math.isfinite(hi) else 1.0
            p = min(max(p_lo + u * (p_hi - p_lo), 1e-12), 1.0 - 1e-12)
            value = min(max(normal.inv_cdf(p), lo), hi)
        return _number_text(value, self.integer)

    def describe(self) -> dict:
        out = {"key": self.key, "spec": self.spec}
        if self.is_distribution:
            out.update(distribution=self.distribution, arguments=list(self.arguments))
        else:
            out["levels"] = list(self.levels)
        return out


def _number_text(value: float, integer: bool) -> str:
    return str(int(round(value))) if integer else repr(float(value))


def _split_items(text: str) -> list[str]:
    """Split ``a,b,[c,d]`` at the commas outside brackets and quotes."""
    items, depth, quote, start = [], 0, "", 0
    for k, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{(":
            depth += 1
        elif ch in "]})":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append(text[start:k].strip())
            start = k + 1
    items.append(text[start:].strip())
    return items


def _vary_error(item: str, problem: str, allowed: str = _SPEC_HELP) -> SceneError:
    return SceneError(problem, subject=f"--vary {item!r}:", allowed=allowed)


def _scene_with(base: Scene, assignments: Mapping[str, str]) -> Scene:
    """``base`` with ``key=text`` overrides, validated as ``--set`` would be."""
    return parse_scene(base.to_dict(), overrides=[f"{k}={v}" for k, v in assignments.items()], source=base.source)


def _check_level(item: str, base: Scene, key: str, text: str) -> None:
    try:
        _scene_with(base, {key: text})
    except SceneError as err:
        raise SceneError(str(err), subject=f"--vary {item!r}:") from None


_DISTRIBUTION = re.compile(r"^\s*([A-Za-z_]+)\s*\((.*)\)\s*$")
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_RANGE = re.compile(rf"^\s*({_NUMBER})\s*:\s*({_NUMBER})\s*:\s*(\d+)\s*$")


def parse_vary(item: str, base: Scene) -> Factor:
    """A `Factor` from ``KEY=SPEC`` (module docstring), checked against ``base``: the key must
    exist, and every level (a distribution: its bounds) must be a valid value of it. Errors
    are SceneError naming the --vary item, the key and what is allowed."""
    key, eq, spec = item.partition("=")
    key, spec = key.strip(), spec.strip()
    if not eq or not key or not spec:
        raise _vary_error(item, "is not of the form KEY=SPEC",
                          allowed="for example physics.basal_friction_angle=10:25:16; SPEC is " + _SPEC_HELP)
    try:
        p = parameter(key)
    except SceneError as err:
        named = str(err) if key in str(err) else f"{key} {err}"
        raise SceneError(named, subject=f"--vary {item!r}:") from None
    numeric = p.type in (int, float)
    integer = p.type is int
    kind_text = f"{key} is a {p.type_name()}"

    match = _DISTRIBUTION.match(spec)
    if match and match.group(1) in DISTRIBUTIONS:
        name = match.group(1)
        if not numeric:
            raise _vary_error(item, f"{kind_text}, not a number", allowed=f"a list of values for {key}, e.g. a,b")
        try:
            args = tuple(float(a) for a in _split_items(match.group(2)))
        except ValueError:
            args = ()
        counts = {"uniform": (2,), "loguniform": (2,), "normal": (2, 4)}[name]
        if len(args) not in counts or not all(math.isfinite(a) for a in args):
            raise _vary_error(item, f"{name}(...) needs {' or '.join(map(str, counts))} finite numbers",
                              allowed="uniform(lo,hi), loguniform(lo,hi), normal(mu,sigma) or normal(mu,sigma,lo,hi)")
        bounds = args if name != "normal" else args[2:]
        if name == "normal" and args[1] <= 0:
            raise _vary_error(item, f"sigma = {args[1]:g} is not positive", allowed="normal(mu,sigma[,lo,hi]) with sigma > 0")
        if bounds and not bounds[0] < bounds[1]:
            raise _vary_error(item, f"the bounds {bounds[0]:g}, {bounds[1]:g} are not increasing", allowed="lo < hi")
        if name == "loguniform" and args[0] <= 0:
            raise _vary_error(item, f"loguniform needs lo > 0 (got {args[0]:g})", allowed="loguniform(lo,hi) with 0 < lo < hi")
        for bound in bounds:
            _check_level(item, base, key, _number_text(bound, integer))
        return Factor(key, spec, distribution=name, arguments=args, integer=integer)
    if match and match.group(1) not in DISTRIBUTIONS and not _RANGE.match(spec):
        raise _vary_error(item, f"{match.group(1)}(...) is not a known distribution")

    match = _RANGE.match(spec)
    if match:
        if not numeric:
            raise _vary_error(item, f"{kind_text}, not a number", allowed=f"a list of values for {key}, e.g. a,b")
        lo, hi, n = float(match.group(1)), float(match.group(2)), int(match.group(3))
        if n < 2:
            raise _vary_error(item, f"a range needs n >= 2 values (got {n})")
        values = np.linspace(lo, hi, n)
        if integer:
            if not np.allclose(values, np.round(values), rtol=0, atol=1e-9):
                raise _vary_error(item, f"{kind_text}: {lo:g}:{hi:g}:{n} gives values that are not whole numbers",
                                  allowed=f"lo:hi:n with (hi - lo) / (n - 1) a whole number for {key}")
            levels = tuple(str(int(round(v))) for v in values)
        else:
            levels = tuple(repr(float(v)) for v in values)
    else:
        levels = tuple(_split_items(spec))
        if any(not text for text in levels):
            raise _vary_error(item, "has an empty item in its list")
    if len(set(levels)) != len(levels):
        raise _vary_error(item, "repeats a value", allowed="distinct values")
    for text in levels:
        _check_level(item, base, key, text)
    return Factor(key, spec, levels=levels, integer=integer)


# --------------------------------------------------------------------------------------------
# Designs
# --------------------------------------------------------------------------------------------


def latin_hypercube(samples: int, dimensions: int, rng: np.random.Generator) -> np.ndarray:
    """``samples`` points in [0, 1)^dimensions, one in each of the ``samples`` equal strata of
    every coordinate (McKay, Beckman & Conover 1979): (permutation + uniform jitter) / samples."""
    strata = np.stack([rng.permutation(samples) for _ in range(dimensions)], axis=1)
    return (strata + rng.random((samples, dimensions))) / samples


# Primitive polynomials and initial direction numbers of Joe & Kuo (2008), "new-joe-kuo-6.21201",
# dimensions 2..12 as (degree s, coefficients a, m_1..m_s); dimension 1 is van der Corput.
_SOBOL_TABLE = (
    (1, 0, (1,)),
    (2, 1, (1, 3)),
    (3, 1, (1, 3, 1)),
    (3, 2, (1, 1, 1)),
    (4, 1, (1, 1, 3, 3)),
    (4, 4, (1, 3, 5, 13)),
    (5, 2, (1, 1, 5, 5, 17)),
    (5, 4, (1, 1, 5, 5, 5)),
    (5, 7, (1, 1, 7, 11, 19)),
    (5, 11, (1, 1, 5, 1, 1)),
    (5, 13, (1, 1, 1, 3, 11)),
)
SOBOL_MAX_DIMENSION = 1 + len(_SOBOL_TABLE)
_SOBOL_BITS = 32


def _direction_numbers(dimension: int) -> np.ndarray:
    """V_k = m_k 2^(B - k), k = 1..B, of one dimension (0-based ``dimension``), by the recurrence
    m_k = 2 a_1 m_(k-1) ^ 4 a_2 m_(k-2) ^ ... ^ 2^s m_(k-s) ^ m_(k-s) (Bratley & Fox 1988)."""
    bits = _SOBOL_BITS
    if dimension == 0:
        m = [1] * bits
    else:
        s, a, initial = _SOBOL_TABLE[dimension - 1]
        m = list(initial)
        for k in range(s, bits):
            value = m[k - s] ^ (m[k - s] << s)
            for i in range(1, s):
                if (a >> (s - 1 - i)) & 1:
                    value ^= m[k - i] << i
            m.append(value)
    return np.array([m[k] << (bits - 1 - k) for k in range(bits)], dtype=np.uint64)


def sobol_points(samples: int, dimensions: int, rng: np.random.Generator | None = None) -> np.ndarray:
    """The first ``samples`` Sobol' points in [0, 1)^dimensions (Gray-code order, Antonov & Saleev
    1979), starting at the origin. With ``rng`` each coordinate is XORed with one random 32-bit
    integer (a random digital shift, which keeps the net structure: for samples = 2^m every
    coordinate still has one point in each interval [k/2^m, (k+1)/2^m))."""
    if not 1 <= dimensions <= SOBOL_MAX_DIMENSION:
        raise ValueError(f"sobol_points dimensions = {dimensions}: allowed 1..{SOBOL_MAX_DIMENSION}")
    if samples > 2 ** _SOBOL_BITS:
        raise ValueError(f"sobol_points samples = {samples}: at most 2^{_SOBOL_BITS}")
    directions = np.stack([_direction_numbers(d) for d in range(dimensions)])  # (d, B)
    integers = np.zeros((samples, dimensions), dtype=np.uint64)
    current = np.zeros(dimensions, dtype=np.uint64)
    for i in range(1, samples):
        current = current ^ directions[:, _lowest_zero_bit(i - 1)]
        integers[i] = current
    if rng is not None:
        integers ^= rng.integers(0, 2 ** _SOBOL_BITS, size=dimensions, dtype=np.uint64)[None, :]
    return integers.astype(np.float64) / float(2 ** _SOBOL_BITS)


def _lowest_zero_bit(n: int) -> int:
    """Index (0-based) of the lowest zero bit of n: the direction number that changes at the next
    Gray-code step."""
    c = 0
    while n & 1:
        n >>= 1
        c += 1
    return c


def centered_l2_discrepancy(points: np.ndarray) -> float:
    """Hickernell's (1998) centred L2 discrepancy of points in [0, 1)^d (lower is more uniform)."""
    x = np.asarray(points, dtype=np.float64)
    n, d = x.shape
    a = np.abs(x - 0.5)
    term1 = (13.0 / 12.0) ** d
    term2 = np.prod(1.0 + 0.5 * a - 0.5 * a * a, axis=1).sum() * 2.0 / n
    diff = np.abs(x[:, None, :] - x[None, :, :])
    term3 = np.prod(1.0 + 0.5 * a[:, None, :] + 0.5 * a[None, :, :] - 0.5 * diff, axis=2).sum() / (n * n)
    return float(math.sqrt(max(term1 - term2 + term3, 0.0)))


@dataclass
class Design:
    """Member k's parameters are ``rows[k]`` (key -> override text); ``unit`` holds the points
    in [0, 1)^d of an lhs or sobol design (None for a grid)."""

    kind: str
    factors: tuple[Factor, ...]
    rows: list[dict[str, str]]
    seed: int | None = None
    unit: np.ndarray | None = None

    @property
    def samples(self) -> int:
        return len(self.rows)

    def describe(self) -> dict:
        return {"design": self.kind, "samples": self.samples, "seed": self.seed,
                "factors": [f.describe() for f in self.factors]}


def make_design(factors: Sequence[Factor], kind: str = "grid", samples: int | None = None,
                seed: int | None = DEFAULT_SEED) -> Design:
    """The members' parameter rows of a ``grid``, ``lhs`` or ``sobol`` design (EnsembleError for a
    combination that is not allowed, e.g. a distribution in a grid or lhs without samples)."""
    factors = tuple(factors)
    if not factors:
        raise EnsembleError("no --vary given; allowed: one or more --vary KEY=SPEC")
    keys = [f.key for f in factors]
    repeated = sorted({k for k in keys if keys.count(k) > 1})
    if repeated:
        raise EnsembleError(f"--vary names {', '.join(repeated)} more than once; allowed: each key once")
    if kind not in DESIGNS:
        raise EnsembleError(f"--design {kind!r} is unknown; allowed: {', '.join(DESIGNS)}")
    if kind == "grid":
        spread = [f for f in factors if f.is_distribution]
        if spread:
            raise EnsembleError(
                f"--vary {spread[0].key}={spread[0].spec} is a distribution, which a grid design cannot enumerate; "
                "allowed: --design lhs or sobol with --samples N, or levels as a list a,b,c or a range lo:hi:n")
        count = math.prod(len(f.levels) for f in factors)
        if samples is not None and samples != count:
            raise EnsembleError(f"--samples {samples} with --design grid, whose product of levels has {count} members; "
                                "allowed: no --samples for a grid (or --design lhs / sobol)")
        rows = [{}]
        for f in factors:  # the first factor varies slowest, as itertools.product
            rows = [{**row, f.key: text} for row in rows for text in f.levels]
        return Design(kind, factors, rows, seed=None)
    if samples is None or samples < 1:
        raise EnsembleError(f"--design {kind} needs --samples N (N >= 1 members)"
                            + (f"; got {samples}" if samples is not None else ""))
    rng = np.random.default_rng(seed)
    if kind == "lhs":
        unit = latin_hypercube(samples, len(factors), rng)
    else:
        if len(factors) > SOBOL_MAX_DIMENSION:
            raise EnsembleError(f"--design sobol varies {len(factors)} keys; allowed: at most {SOBOL_MAX_DIMENSION} "
                                "(the direction-number table), or --design lhs")
        unit = sobol_points(samples, len(factors), rng)
    rows = [{f.key: f.text_at(float(u)) for f, u in zip(factors, point)} for point in unit]
    return Design(kind, factors, rows, seed=seed, unit=unit)


# --------------------------------------------------------------------------------------------
# Members
# --------------------------------------------------------------------------------------------


def member_name(index: int, count: int) -> str:
    """m0000, m0001, ... (more digits beyond 10000 members)."""
    return f"m{index:0{max(4, len(str(count - 1)))}d}"


@dataclass(frozen=True)
class Member:
    """One run of an ensemble: its complete scene and output directory."""

    index: int
    name: str
    parameters: dict  # key -> value as it stands in the scene (plain JSON types)
    scene: Scene
    outdir: Path


def _plain_value(value: Any) -> Any:
    if hasattr(value, "value") and not isinstance(value, (int, float, str)):  # an Enum
        return value.value
    if isinstance(value, (list, tuple)):
        return [_plain_value(v) for v in value]
    return value


def _scene_value(scene: Scene, key: str) -> Any:
    section, _, name = key.partition(".")
    return _plain_value(getattr(getattr(scene, section), name))


def member_settings(maps: Iterable[str] | None = None, snapshots: bool = False) -> list[str]:
    """The overrides every member gets: its maps, snapshots off unless asked for, no progress bar."""
    names = [str(getattr(m, "value", m)) for m in (DEFAULT_MAPS if maps is None else maps)]
    return [f"output.maps=[{','.join(json.dumps(n) for n in names)}]",
            f"output.snapshots={'true' if snapshots else 'false'}", "run.progress=never"]


def build_members(base: Scene, design: Design, outdir, *, maps: Iterable[str] | None = None,
                  snapshots: bool = False) -> list[Member]:
    """Every member's complete scene: ``base`` with `member_settings` and the design row. Member
    directories are absolute (workers may run elsewhere)."""
    outdir = Path(os.path.abspath(outdir))
    try:
        base = parse_scene(base.to_dict(), overrides=member_settings(maps, snapshots), source=base.source)
    except SceneError as err:
        if err.key == "output.maps":
            raise SceneError(str(err), subject="--maps:") from None
        raise
    members = []
    for index, row in enumerate(design.rows):
        name = member_name(index, design.samples)
        try:
            scene = _scene_with(base, row)
        except SceneError as err:
            listed = ", ".join(f"{k} = {v}" for k, v in row.items())
            raise SceneError(str(err), subject=f"ensemble member {name} ({listed}):") from None
        params = {f.key: _scene_value(scene, f.key) for f in design.factors}
        members.append(Member(index, name, params, scene, outdir / MEMBERS_DIR / name))
    return members


def _design_record(design: Design, members: Sequence[Member]) -> dict:
    record = {"format": DESIGN_FORMAT, **design.describe(),
              "members": [{"name": m.name, "parameters": m.parameters} for m in members]}
    if design.unit is not None:
        record["unit_points"] = design.unit.tolist()
    return record


def _csv_value(value: Any) -> str:
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def read_design(outdir) -> dict:
    """OUTDIR/design.json (EnsembleError if it is missing or unreadable)."""
    path = Path(outdir) / "design.json"
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise EnsembleError(f"'{path}' not found: '{outdir}' is not an ensemble directory; allowed: the -o "
                            "directory of a warpflow ensemble run") from None
    except (OSError, ValueError) as exc:
        raise EnsembleError(f"'{path}' cannot be read ({exc}); allowed: the design.json a warpflow ensemble wrote") from None


def prepare_ensemble_dir(outdir, design: Design, members: Sequence[Member]) -> Path:
    """Write design.csv, design.json and each unfinished member's scene.toml. A directory that
    holds the design of another ensemble is refused (EnsembleError): the same command may be
    rerun there (complete members are skipped), a different one needs another directory."""
    from .outputs import OutputError, _writing
    from .summary import write_atomic, write_json_atomic

    out = Path(outdir)
    record = _design_record(design, members)
    old_path = out / "design.json"
    if old_path.exists():
        old = read_design(out)
        comparable = ("design", "samples", "seed", "factors", "members")
        if json.loads(json.dumps({k: old.get(k) for k in comparable})) != json.loads(
                json.dumps({k: record.get(k) for k in comparable})):
            changed = [k for k in comparable if json.dumps(old.get(k)) != json.dumps(record.get(k))]
            raise EnsembleError(
                f"'{out}' holds another ensemble design ({', '.join(changed)} differ from this command's); allowed: "
                "rerun the command that wrote it there (complete members are skipped), or choose another -o")
    try:
        (out / MEMBERS_DIR).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"output directory '{out}' cannot be created ({exc.strerror or exc}); "
                          "choose another directory with -o") from None
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["member", *[f.key for f in design.factors]])
    for m in members:
        writer.writerow([m.name, *[_csv_value(m.parameters[f.key]) for f in design.factors]])
    with _writing(out / "design.csv", "writing"):
        write_atomic(out / "design.csv", lambda f: f.write(buffer.getvalue().encode("utf-8")))
        write_json_atomic(out / "design.json", record)
    for m in members:
        if member_complete(m):
            continue
        with _writing(m.outdir / "scene.toml", "writing"):
            m.outdir.mkdir(parents=True, exist_ok=True)
            text = m.scene.to_toml().encode("utf-8")
            write_atomic(m.outdir / "scene.toml", lambda f, text=text: f.write(text))
    return out


def member_complete(member: Member) -> bool:
    """True if the member's summary.json exists (it is written last) for this very scene."""
    if not (member.outdir / "summary.json").is_file():
        return False
    try:
        text = (member.outdir / "scene.toml").read_text(encoding="utf-8")
        return parse_scene(text, source=str(member.outdir / "scene.toml")) == member.scene
    except (OSError, SceneError, UnicodeDecodeError):
        return False


# --------------------------------------------------------------------------------------------
# Running members
# --------------------------------------------------------------------------------------------


def run_member(scene: Scene, outdir, *, maps: Iterable[str] | None = None, device: str = "cpu",
               precision: str | None = None, log=None, stepped=None) -> dict:
    """Run one member into ``outdir`` (`warpflow.outputs.run_to_directory`): scene.toml, the maps
    of ``maps`` (default: the scene's ``output.maps``) and summary.json, written last. Returns the
    summary dict; errors propagate (`run_batch` records them). ``stepped``: the member was
    stepped in a batch (`warpflow.batched.step_members`); only its outputs are written."""
    from .outputs import run_to_directory

    if maps is not None:
        names = [str(getattr(m, "value", m)) for m in maps]
        scene = parse_scene(scene.to_dict(), overrides=[f"output.maps=[{','.join(json.dumps(n) for n in names)}]"],
                            source=scene.source)
    return run_to_directory(scene, outdir, device=device, precision=precision, progress="never",
                            log=log or _stderr_log, stepped=stepped)


def _stderr_log(*args, file=None, **kwargs):
    print(*args, file=sys.stderr, **kwargs)


def _user_error_types() -> tuple[type[BaseException], ...]:
    from .checkpoint import CheckpointError
    from .outputs import OutputError
    from .simulation import SimulationError

    errors: list[type[BaseException]] = [SceneError, OutputError, SimulationError, CheckpointError, FileNotFoundError]
    try:
        from .dem.raster import RasterError

        errors.append(RasterError)
    except ImportError:
        pass
    return tuple(errors)


def _member_result(member: Member, status: str, **extra) -> dict:
    return {"member": member.name, "index": member.index, "status": status, "outdir": str(member.outdir),
            "parameters": member.parameters, **extra}


def write_member_error(member: Member, text: str) -> None:
    """OUTDIR/members/mNNNN/error.txt (a rerun removes it before running the member again)."""
    from .summary import write_atomic

    try:
        member.outdir.mkdir(parents=True, exist_ok=True)
        data = (text.rstrip() + "\n").encode("utf-8")
        write_atomic(member.outdir / "error.txt", lambda f: f.write(data))
    except OSError:
        pass  # the report still carries the error


def run_batch(members: Sequence[Member], *, device: str = "cpu", precision: str | None = None,
              runner: Callable[..., dict] | None = None, log=None, batched: bool = True) -> list[dict]:
    """Run a batch of members: the single entry point through which every member runs, serially
    or inside a Dask task. Returns one result dict per member: ``status`` "done", "skipped"
    (already complete) or "failed" (``error`` holds the message, also in error.txt; a failure
    does not stop the other members), ``wall_time_s``, the footprint numbers and ``warnings``
    (the distinct UserWarning messages of the run, e.g. a DEM without CRS, for the caller to
    show once).

    With ``batched`` (default) and the default runner, the unfinished members that can share
    one batch (`warpflow.batched.batch_group_key`: the same grid, model, kernel specialisation
    and [numerics], no snapshots; they may differ in physics parameters, release and run length)
    are stepped together on the device (`warpflow.batched.step_members`: each member keeps its
    own dt, and its results are bitwise those of its own run), then each writes its maps and
    summary.json as a member run alone does; ``batch`` in its result says with how many. The
    others (two-phase models, members with snapshots, a group of one, ``batched=False`` or a
    ``runner`` of the caller's) run one after another through ``runner`` (default `run_member`).
    If the batch as a whole fails (device memory, a bug), its members run one after another
    instead, and a member that cannot be set up or turns non-finite in the batch runs alone, so
    that every failure is reported with the member's own message.
    """
    todo = []
    results: dict[str, dict] = {}
    for member in members:
        if member_complete(member):
            results[member.name] = _member_result(member, "skipped", wall_time_s=0.0)
            continue
        (member.outdir / "error.txt").unlink(missing_ok=True)
        todo.append(member)
    stepped: dict[str, Any] = {}
    notes: dict[str, str] = {}
    if batched and runner is None:
        for group in batch_groups(todo, precision):
            stepped.update(_step_group(group, device, precision, notes))
    for member in todo:
        results[member.name] = _run_member_result(member, runner or run_member, stepped.get(member.name),
                                                  notes.get(member.name), device=device, precision=precision, log=log)
    return [results[m.name] for m in members]


def batch_groups(members: Sequence[Member], precision: str | None = None) -> list[list[Member]]:
    """The groups of two or more members that can be stepped as one batch
    (`warpflow.batched.batch_group_key`), in design order."""
    from .batched import batch_group_key

    groups: dict[str, list[Member]] = {}
    for m in members:
        key = batch_group_key(m.scene, precision)
        if key is not None:
            groups.setdefault(key, []).append(m)
    return [group for group in groups.values() if len(group) > 1]


def _step_group(group: Sequence[Member], device: str, precision: str | None, notes: dict[str, str]) -> dict:
    """Step one group as a batch; {member name: SteppedMember} for the members that finished in
    it. A batch that fails as a whole leaves a note for each member, which then runs alone."""
    from .batched import step_members

    t0 = time.perf_counter()
    with warnings.catch_warnings():  # the members' own runs report their warnings (DEM without CRS, ...)
        warnings.simplefilter("ignore", UserWarning)
        try:
            outcomes = step_members([m.scene for m in group], device=device, precision=precision)
        except Exception as exc:  # the batch as a whole: its members run one after another
            first = f"{type(exc).__name__}: {exc}".strip().splitlines()[0]
            note = (f"stepping {len(group)} members ({group[0].name} ... {group[-1].name}) as one batch failed "
                    f"({first}); they ran one after another")
            for m in group:
                notes[m.name] = note
            return {}
    elapsed = time.perf_counter() - t0
    done = {m.name: o for m, o in zip(group, outcomes) if o is not None}
    for o in done.values():  # its share of the whole batch's wall time, setup included
        o.summary_extra["batch"]["wall_time_share"] = elapsed / len(group)
    return done


def _run_member_result(member: Member, runner: Callable[..., dict], stepped, note: str | None, *, device: str,
                       precision: str | None, log) -> dict:
    """Run (or, if ``stepped``, write the outputs of) one member and turn the outcome into its result."""
    user_errors = _user_error_types()
    t0 = time.perf_counter()
    extra = {"stepped": stepped} if stepped is not None else {}
    with warnings.catch_warnings(record=True) as caught:  # passed on once, not once per member
        warnings.simplefilter("always", UserWarning)
        try:
            summary = runner(member.scene, member.outdir, maps=None, device=device, precision=precision, log=log,
                             **extra)
            error = None
        except user_errors as exc:
            error = f"{type(exc).__name__}: {exc}"
        except Exception as exc:  # a bug, kept with its traceback; the other members go on
            error = f"{type(exc).__name__}: {exc}\n\n{traceback.format_exc()}"
    messages = list(dict.fromkeys(str(w.message) for w in caught if issubclass(w.category, UserWarning)))
    if note:
        messages.append(note)
    wall = time.perf_counter() - t0
    batch = {}
    if stepped is not None:
        info = stepped.summary_extra["batch"]
        wall += info["wall_time_share"]
        batch = {"batch": info["members"]}
    if error is not None:
        write_member_error(member, error)
        return _member_result(member, "failed", error=error, wall_time_s=wall, warnings=messages, **batch)
    footprint = summary.get("extra", {}).get("footprint") or {}
    return _member_result(
        member, "done", wall_time_s=wall, warnings=messages, steps=summary.get("steps"),
        runout_length=footprint.get("runout_length"), affected_area=footprint.get("affected_area"),
        deposit_volume=footprint.get("deposit_volume"), **batch)


def batch_key(scene: Scene) -> str:
    """Members with equal keys share the grid and the compiled kernels: [terrain], the model and
    the precision."""
    return json.dumps([scene.terrain.to_dict(), str(scene.physics.model), str(scene.numerics.precision)],
                      sort_keys=True, default=str)


def plan_batches(members: Sequence[Member], batch_size: int | None = 1, workers: int = 1) -> list[list[Member]]:
    """Members grouped by `batch_key`, in design order, cut into batches of at most ``batch_size``;
    ``batch_size=None`` deals each group out to ``workers`` batches (one per worker: the most
    members stepped together, `run_batch`), member k to batch k mod ``workers``, so that a factor
    that varies along the design (and with it the members' step counts) is spread evenly."""
    if batch_size is not None and batch_size < 1:
        raise EnsembleError(f"--batch-size {batch_size}; allowed: an integer >= 1")
    groups: dict[str, list[Member]] = {}
    for m in members:
        groups.setdefault(batch_key(m.scene), []).append(m)
    out = []
    for group in groups.values():
        if batch_size is None:
            n = max(1, min(workers, len(group)))
            out += [group[k::n] for k in range(n)]
        else:
            out += [group[k:k + batch_size] for k in range(0, len(group), batch_size)]
    return out


#: Set in a Dask worker process by `warpflow.ensemble_dask.PinDevice`: the device its members use.
WORKER_DEVICE: str | None = None


def _batch_task(members: Sequence[Member], device: str, precision: str | None, runner, batched: bool = True
                ) -> list[dict]:
    """A Dask task: one batch on this worker's device (the pinned GPU, if any)."""
    import socket

    results = run_batch(members, device=WORKER_DEVICE or device, precision=precision, runner=runner,
                        batched=batched)
    where = f"{socket.gethostname()}:{os.getpid()}"
    return [{**r, "worker": where, "device": WORKER_DEVICE or device} for r in results]


def run_ensemble(members: Sequence[Member], *, workers: int | None = None, scheduler: str | None = None,
                 gpus: Sequence[int] | None = None, batch_size: int | None = None, retries: int = 2,
                 device: str = "cpu", precision: str | None = None, runner: Callable[..., dict] | None = None,
                 on_result: Callable[[dict], None] | None = None, batched: bool = True) -> list[dict]:
    """Run every member; returns their results (see `run_batch`) in design order.

    Without ``workers`` and ``scheduler`` the batches run one after another in this process.
    ``workers=N`` starts a `distributed.LocalCluster` of N processes with one thread each;
    ``scheduler`` connects to a running Dask scheduler instead. Each batch is one task; a task
    whose worker dies is rerun elsewhere up to ``retries`` times (the scheduler's
    allowed-failures; also distributed's ``retries=`` for errors outside the members). ``gpus``
    pins worker k to ``cuda:gpus[k % len(gpus)]`` (k: the trailing number of the worker's name,
    see `warpflow.ensemble_dask.PinDevice`). ``on_result`` is called with each result as it
    arrives (members write their own files as they finish).

    ``batch_size`` members at most per batch; None (default): one batch per grid serially, and
    one per worker on Dask (`plan_batches`). ``batched``: step the members of a batch together
    where they can be (`run_batch`); False runs them one after another."""
    results: dict[str, dict] = {}
    complete_before = {m.name for m in members if member_complete(m)}

    def record(result: dict) -> None:
        if result["status"] == "skipped" and result["member"] not in complete_before:
            # completed in this run by an earlier attempt of its task (whose worker then died)
            result = {**result, "status": "done", "wall_time_s": None}
        results[result["member"]] = result
        if on_result is not None:
            on_result(result)

    if workers is None and scheduler is None:
        if gpus:
            raise EnsembleError("--gpus needs --workers N or --scheduler ADDRESS (one GPU per worker); allowed: "
                                "--device cuda:K for a serial ensemble on one GPU")
        for batch in plan_batches(members, batch_size):
            for result in run_batch(batch, device=device, precision=precision, runner=runner, batched=batched):
                record(result)
    else:
        try:
            from .ensemble_dask import run_batches_on_dask
        except ImportError as exc:
            raise EnsembleError(f"--workers / --scheduler need Dask ({exc}); allowed: install it with "
                                "pip install 'warpflow[ensemble]', or run serially without --workers") from None
        run_batches_on_dask(lambda n: plan_batches(members, batch_size, workers=n),
                            functools.partial(_batch_task, batched=batched), record, workers=workers,
                            scheduler=scheduler, gpus=gpus, retries=retries, device=device, precision=precision,
                            runner=runner)
    return [results[m.name] for m in members if m.name in results]


def lost_batch_results(batch: Sequence[Member], error: str) -> list[dict]:
    """Results for the members of a batch whose task failed as a whole (its workers kept dying):
    complete members count as done, the others failed with ``error`` (also in error.txt)."""
    out = []
    for member in batch:
        if member_complete(member):
            out.append(_member_result(member, "done", wall_time_s=None))
        else:
            write_member_error(member, error)
            out.append(_member_result(member, "failed", error=error, wall_time_s=None))
    return out


def write_report(outdir, results: Sequence[dict], extra: Mapping[str, Any] | None = None) -> dict:
    """OUTDIR/report.json: the count of members done, skipped and failed, and each result."""
    from .summary import write_json_atomic

    counts = {s: sum(r["status"] == s for r in results) for s in ("done", "skipped", "failed")}
    report = {"members": len(results), **counts, **dict(extra or {}), "results": list(results)}
    write_json_atomic(Path(outdir) / "report.json", report)
    return report


def result_line(result: dict) -> str:
    """One line per member for the terminal."""
    params = ", ".join(f"{k} = {_csv_value(v)}" for k, v in result["parameters"].items())
    if result["status"] == "failed":
        first = result.get("error", "").strip().splitlines()[0] if result.get("error") else ""
        return f"{result['member']} ({params}): FAILED: {first}"
    if result["status"] == "skipped":
        return f"{result['member']} ({params}): complete before, skipped"
    runout = result.get("runout_length")
    wall = result.get("wall_time_s")
    return (f"{result['member']} ({params}): done"
            + (f" in {wall:.3g} s" if wall is not None else "")
            + (f" (stepped with {result['batch'] - 1} other members)" if result.get("batch") else "")
            + (f", runout {runout:.5g} m" if runout is not None else ""))
