"""Read and write Acclaim ASF skeleton files (Acclaim Skeleton File Definition v1.10).

The whole spec is accepted: keywords case-insensitive; ``:units`` keys in any order (missing
ones defaulted: mass 1, length 1, angle deg); ``:documentation`` kept verbatim; ``:root``
``order`` any permutation of TX TY TZ RX RY RZ and ``axis`` any of the six orders;
``:bonedata`` blocks with ``id`` / ``name`` / ``direction`` / ``length`` / ``axis a b c ORDER`` /
``dof`` (any subset and order of rx ry rz tx ty tz l) / ``limits`` (``inf``/``-inf``, spread
over several lines) / ``bodymass`` / ``cofmass``; unknown keywords ignored; ``:hierarchy``
lines in any order; ``:skin``.  Parentheses and commas are whitespace; ``#`` starts a
comment.  Real-file quirks (CRLF/LF/mixed endings, tabs, trailing spaces, Latin-1 comment
bytes, exponents like ``-1.65488e-014``, non-contiguous ids, zero-length bones, non-unit
directions) are accepted; direction vectors are normalised (the given ``length`` is kept).

Every number stays in the file's units ("ASF units").  Bad input raises
:class:`~musclemotion.errors.MusclemotionError` naming the file and line.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from ..atomic import atomic_open
from ..errors import MusclemotionError
from ..skeleton import AXIS_ORDERS, DOF_CHANNELS, Bone, Root, Skeleton, Units
from ._text import as_bytes, check_text, decode, fmt, normalise_newlines

_SECTIONS = (":version", ":name", ":units", ":documentation", ":root", ":bonedata",
             ":hierarchy", ":skin")
_BONE_KEYS = ("id", "name", "direction", "length", "axis", "dof", "limits", "bodymass",
              "cofmass", "begin", "end")
_ROOT_CHANNELS = ("tx", "ty", "tz", "rx", "ry", "rz")
_ANGLE_UNITS = {"deg": "deg", "degree": "deg", "degrees": "deg",
                "rad": "rad", "radian": "rad", "radians": "rad"}


def _tokens(line: str) -> list[str]:
    """Tokens of one non-documentation line: ``#`` comment removed, ``( ) ,`` = spaces."""
    hash_at = line.find("#")
    if hash_at >= 0:
        line = line[:hash_at]
    if "(" in line or ")" in line or "," in line:
        line = line.replace("(", " ").replace(")", " ").replace(",", " ")
    return line.split()


def _number(tok: str, what: str, source: str, line: int, *, allow_inf: bool = False) -> float:
    """``tok`` as a float, or a MusclemotionError naming ``what`` it should be."""
    try:
        if "_" in tok:
            raise ValueError(tok)
        x = float(tok)
    except ValueError:
        raise MusclemotionError(f"{what}: {tok!r} is not a number", file=source,
                                line=line) from None
    if math.isnan(x) or (math.isinf(x) and not allow_inf):
        raise MusclemotionError(f"{what}: {tok!r} is not a finite number", file=source,
                                line=line)
    return x


def _vector(toks: list[str], n: int, what: str, source: str, line: int) -> np.ndarray:
    """Exactly ``n`` finite numbers from ``toks`` (the values after the keyword)."""
    if len(toks) != n:
        raise MusclemotionError(f"{what} needs {n} number{'s' * (n != 1)}, found {len(toks)}",
                                file=source, line=line)
    return np.array([_number(t, what, source, line) for t in toks], dtype=np.float64)


def _axis_order(tok: str, what: str, source: str, line: int) -> str:
    order = tok.upper()
    if order not in AXIS_ORDERS:
        raise MusclemotionError(f"{what}: unknown axis order {tok!r} (expected one of "
                                f"{', '.join(AXIS_ORDERS)})", file=source, line=line)
    return order


@dataclass
class _BoneDraft:
    """A bone while its ``begin ... end`` block is being read."""

    line: int
    name: str | None = None
    name_line: int = 0
    id: int | None = None
    direction: np.ndarray | None = None
    length: float | None = None
    axis: np.ndarray = field(default_factory=lambda: np.zeros(3))
    axis_order: str = "XYZ"
    dof: tuple[str, ...] = ()
    dof_line: int = 0
    limits: list[float] | None = None
    limits_line: int = 0
    bodymass: float | None = None
    cofmass: float | None = None

    def finish(self, source: str) -> Bone:
        if self.name is None:
            raise MusclemotionError("bone has no name", file=source, line=self.line)
        if self.direction is None:
            raise MusclemotionError(f"bone {self.name!r} has no direction", file=source,
                                    line=self.line)
        if self.length is None:
            raise MusclemotionError(f"bone {self.name!r} has no length", file=source,
                                    line=self.line)
        n = len(self.dof)
        if self.limits is None:
            limits = np.tile([-np.inf, np.inf], (n, 1))
        else:
            if len(self.limits) != 2 * n:
                raise MusclemotionError(
                    f"bone {self.name!r}: limits need {2 * n} numbers (a lower/upper pair per "
                    f"dof {' '.join(self.dof) or '(none)'}), found {len(self.limits)}",
                    file=source, line=self.limits_line)
            limits = np.array(self.limits, dtype=np.float64).reshape(n, 2)
        norm = float(np.linalg.norm(self.direction))
        unit = self.direction / norm if norm > 0 else self.direction.copy()
        return Bone(name=self.name, direction=unit, length=self.length, axis=self.axis,
                    axis_order=self.axis_order, dof=self.dof, limits=limits, id=self.id,
                    direction_as_written=self.direction, bodymass=self.bodymass,
                    cofmass=self.cofmass, line=self.line)


def _is_number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def parse_asf(data: bytes | str, source: str = "<string>") -> Skeleton:
    """Parse the text of an ASF file into a :class:`~musclemotion.skeleton.Skeleton`.

    Args:
        data: the file's bytes (any line endings; comments may be Latin-1) or text.
        source: the name used in error messages and kept as ``Skeleton.source``.

    Returns:
        The skeleton, bones breadth-first from the root; numbers in ASF units (lengths in
        the file's length unit, angles in its angle unit), directions unit-normalised.

    Raises:
        MusclemotionError: naming ``source`` and the line, for any malformed input.
    """
    raw = as_bytes(data)
    check_text(raw, source)
    lines = decode(normalise_newlines(raw)).split("\n")

    version = "1.10"
    name = ""
    units: dict[str, object] = {}
    unit_extra: list[tuple[str, str]] = []
    doc_lines: list[str] = []
    root_kw: dict[str, object] = {}
    drafts: list[_BoneDraft] = []
    hierarchy: list[tuple[str, tuple[str, ...], int]] = []
    skin: list[str] = []
    seen_bonedata = False
    seen: dict[str, int] = {}

    section = ""
    bone: _BoneDraft | None = None
    in_limits = False
    n_lines = len(lines)
    i = 0
    while i < n_lines:
        raw_line = lines[i]
        lineno = i + 1
        i += 1
        stripped = raw_line.strip()
        if section == ":documentation":
            first = stripped.split(None, 1)[0].lower() if stripped else ""
            if not (raw_line.startswith(":") or first in _SECTIONS):
                doc_lines.append(raw_line)
                continue
        if not stripped or stripped.startswith("#"):
            continue
        toks = _tokens(raw_line)
        if not toks:
            continue
        key = toks[0].lower()

        if key.startswith(":"):
            if bone is not None:
                raise MusclemotionError(
                    f"bone {bone.name or '(unnamed)'!r} (begin at line {bone.line}) is never "
                    f"closed: {toks[0]} at line {lineno} before its 'end'",
                    file=source, line=bone.line)
            section = key
            if key in seen and key in _SECTIONS:
                raise MusclemotionError(f"{toks[0]} appears twice (first at line {seen[key]})",
                                        file=source, line=lineno)
            seen[key] = lineno
            rest = toks[1:]
            if key == ":version":
                version = " ".join(rest)
            elif key == ":name":
                name = raw_line.split(None, 1)[1].split("#")[0].strip() if rest else ""
            elif key == ":documentation":
                after = raw_line.split(None, 1)
                if len(after) > 1 and after[1].strip():
                    doc_lines.append(after[1])
            elif key == ":bonedata":
                seen_bonedata = True
            elif key == ":units" and rest:
                _units_tokens(rest, units, unit_extra, source, lineno)
            elif key == ":root" and rest:
                _root_tokens(rest, root_kw, source, lineno)
            elif key == ":skin" and rest:
                skin.append(" ".join(rest))
            continue

        if section == ":units":
            _units_tokens(toks, units, unit_extra, source, lineno)
        elif section == ":root":
            _root_tokens(toks, root_kw, source, lineno)
        elif section == ":bonedata":
            if key == "begin":
                if bone is not None:
                    raise MusclemotionError(
                        f"bone {bone.name or '(unnamed)'!r} (begin at line {bone.line}) is "
                        f"never closed: another 'begin' at line {lineno}",
                        file=source, line=bone.line)
                bone = _BoneDraft(line=lineno)
                in_limits = False
                rest = toks[1:]
                if rest:  # "begin id 1" on one line: treat the rest as its own line
                    lines.insert(i, " ".join(rest))
                    n_lines += 1
                continue
            if bone is None:
                if key == "end":
                    raise MusclemotionError("'end' without a matching 'begin' in :bonedata",
                                            file=source, line=lineno)
                continue  # stray vendor data between bones: ignored
            if in_limits and key not in _BONE_KEYS:
                if _is_number(toks[0]) or raw_line.lstrip().startswith("("):
                    assert bone.limits is not None
                    bone.limits.extend(_number(t, f"bone {bone.name!r} limits", source, lineno,
                                               allow_inf=True) for t in toks)
                    continue
            in_limits = False
            _bone_line(bone, key, toks, source, lineno)
            if key == "limits":
                in_limits = True
            elif key == "end":
                drafts.append(bone)
                bone = None
        elif section == ":hierarchy":
            if key in ("begin", "end"):
                continue
            hierarchy.append((toks[0], tuple(toks[1:]), lineno))
        elif section == ":skin":
            skin.append(" ".join(toks))
        # other sections (vendor keywords): ignored

    if bone is not None:
        raise MusclemotionError(
            f"bone {bone.name or '(unnamed)'!r} (begin at line {bone.line}) is never closed: "
            "end of file before its 'end'", file=source, line=bone.line)
    if not seen_bonedata:
        raise MusclemotionError("no :bonedata section (not an ASF skeleton?)", file=source,
                                line=seen.get(":hierarchy", n_lines))
    bones = [d.finish(source) for d in drafts]
    _check_unique(drafts, source)
    ordered, parents = _resolve_hierarchy(bones, drafts, hierarchy, source,
                                          seen.get(":hierarchy"))
    documentation = "\n".join(doc_lines)
    root = Root(
        order=tuple(root_kw.get("order", Root().order)),  # type: ignore[arg-type]
        axis=str(root_kw.get("axis", "XYZ")),
        position=np.asarray(root_kw.get("position", np.zeros(3)), dtype=np.float64),
        orientation=np.asarray(root_kw.get("orientation", np.zeros(3)), dtype=np.float64))
    return Skeleton(
        name=name, bones=tuple(ordered), parents=parents, root=root,
        units=Units(mass=float(units.get("mass", 1.0)),  # type: ignore[arg-type]
                    length=float(units.get("length", 1.0)),  # type: ignore[arg-type]
                    angle=str(units.get("angle", "deg")), extra=tuple(unit_extra)),
        version=version, documentation=documentation, skin=tuple(skin),
        hierarchy=tuple((p, c) for p, c, _ in hierarchy), source=source)


def _units_tokens(toks: list[str], units: dict[str, object], extra: list[tuple[str, str]],
                  source: str, line: int) -> None:
    """Key/value pairs of ``:units`` (several pairs may share a line)."""
    if len(toks) % 2:
        raise MusclemotionError(f":units: expected 'key value' pairs, got {' '.join(toks)!r}",
                                file=source, line=line)
    for k, v in zip(toks[::2], toks[1::2], strict=True):
        kl = k.lower()
        if kl in ("mass", "length"):
            x = _number(v, f":units {kl}", source, line)
            if kl == "length" and x <= 0:
                raise MusclemotionError(f":units length must be positive, got {v}",
                                        file=source, line=line)
            units[kl] = x
        elif kl == "angle":
            if v.lower() not in _ANGLE_UNITS:
                raise MusclemotionError(f":units angle must be deg or rad, got {v!r}",
                                        file=source, line=line)
            units["angle"] = _ANGLE_UNITS[v.lower()]
        else:
            extra.append((k, v))


def _root_tokens(toks: list[str], root: dict[str, object], source: str, line: int) -> None:
    """One line of ``:root`` (``order``, ``axis``, ``position``, ``orientation``)."""
    key, rest = toks[0].lower(), toks[1:]
    if key == "order":
        order = []
        for t in rest:
            if t.lower() not in _ROOT_CHANNELS:
                raise MusclemotionError(f":root order: unknown channel {t!r} (expected "
                                        "TX TY TZ RX RY RZ)", file=source, line=line)
            if t.upper() in order:
                raise MusclemotionError(f":root order: channel {t!r} listed twice",
                                        file=source, line=line)
            order.append(t.upper())
        root["order"] = tuple(order)
    elif key == "axis":
        if len(rest) != 1:
            raise MusclemotionError(f":root axis needs one order token, found {len(rest)}",
                                    file=source, line=line)
        root["axis"] = _axis_order(rest[0], ":root axis", source, line)
    elif key in ("position", "orientation"):
        root[key] = _vector(rest, 3, f":root {key}", source, line)
    # other keys: vendor specific, ignored


def _bone_line(bone: _BoneDraft, key: str, toks: list[str], source: str, line: int) -> None:
    """Apply one keyword line inside a ``begin ... end`` block."""
    rest = toks[1:]
    who = f"bone {bone.name!r}" if bone.name else "bone"
    if key == "id":
        if len(rest) != 1:
            raise MusclemotionError(f"{who} id needs one integer, found {len(rest)} values",
                                    file=source, line=line)
        try:
            bone.id = int(rest[0])
        except ValueError:
            raise MusclemotionError(f"{who} id: {rest[0]!r} is not an integer", file=source,
                                    line=line) from None
    elif key == "name":
        if len(rest) != 1:
            raise MusclemotionError(f"bone name must be one word, found {len(rest)}",
                                    file=source, line=line)
        if rest[0].lower() == "root":
            raise MusclemotionError("a bone may not be called 'root' (the root is not a bone)",
                                    file=source, line=line)
        bone.name, bone.name_line = rest[0], line
    elif key == "direction":
        bone.direction = _vector(rest, 3, f"{who} direction", source, line)
    elif key == "length":
        bone.length = float(_vector(rest, 1, f"{who} length", source, line)[0])
        if bone.length < 0:
            raise MusclemotionError(f"{who} length is negative ({rest[0]})", file=source,
                                    line=line)
    elif key == "axis":
        if len(rest) != 4:
            raise MusclemotionError(f"{who} axis needs 3 angles and an order token (e.g. "
                                    f"'axis 0 0 20 XYZ'), found {len(rest)} values",
                                    file=source, line=line)
        bone.axis = _vector(rest[:3], 3, f"{who} axis", source, line)
        bone.axis_order = _axis_order(rest[3], f"{who} axis", source, line)
    elif key == "dof":
        dof: list[str] = []
        for t in rest:
            tl = t.lower()
            if tl not in DOF_CHANNELS:
                raise MusclemotionError(f"{who} dof: unknown channel {t!r} (expected any of "
                                        f"{' '.join(DOF_CHANNELS)})", file=source, line=line)
            if tl in dof:
                raise MusclemotionError(f"{who} dof: channel {t!r} listed twice",
                                        file=source, line=line)
            dof.append(tl)
        bone.dof, bone.dof_line = tuple(dof), line
    elif key == "limits":
        bone.limits_line = line
        bone.limits = [_number(t, f"{who} limits", source, line, allow_inf=True) for t in rest]
    elif key in ("bodymass", "cofmass"):
        if not rest:
            raise MusclemotionError(f"{who} {key} needs a number", file=source, line=line)
        # only the first value is read: the spec's own example writes "cofmass 1.0 end"
        setattr(bone, key, _number(rest[0], f"{who} {key}", source, line))
    # "end" and vendor keywords: nothing to do here


def _check_unique(drafts: list[_BoneDraft], source: str) -> None:
    names: dict[str, _BoneDraft] = {}
    ids: dict[int, _BoneDraft] = {}
    for d in drafts:
        assert d.name is not None
        low = d.name.lower()
        if low in names:
            first = names[low]
            raise MusclemotionError(f"duplicate bone name {d.name!r} (first defined at line "
                                    f"{first.name_line})", file=source, line=d.name_line)
        names[low] = d
        if d.id is not None:
            if d.id in ids:
                raise MusclemotionError(f"bone {d.name!r}: id {d.id} already used by bone "
                                        f"{ids[d.id].name!r} (ids must be unique)",
                                        file=source, line=d.line)
            ids[d.id] = d


def _resolve_hierarchy(bones: list[Bone], drafts: list[_BoneDraft],
                       hierarchy: list[tuple[str, tuple[str, ...], int]], source: str,
                       hier_line: int | None) -> tuple[list[Bone], np.ndarray]:
    """Breadth-first bone order and parent indices from ``:hierarchy`` lines (any order)."""
    exact = {b.name: k for k, b in enumerate(bones)}
    lower = {b.name.lower(): k for k, b in enumerate(bones)}

    def lookup(nm: str, line: int, role: str) -> int:
        if nm in exact:
            return exact[nm]
        if nm.lower() in lower:
            return lower[nm.lower()]
        raise MusclemotionError(f":hierarchy names {nm!r} as a {role}, but no bone of that "
                                "name is defined in :bonedata", file=source, line=line)

    parent_of: dict[int, tuple[int, int]] = {}  # child -> (parent (-1 root), line)
    children: dict[int, list[int]] = {}
    for parent_name, kids, line in hierarchy:
        p = -1 if parent_name.lower() == "root" else lookup(parent_name, line, "parent")
        for kid in kids:
            if kid.lower() == "root":
                raise MusclemotionError(":hierarchy lists 'root' as a child (a cycle through "
                                        "the root)", file=source, line=line)
            c = lookup(kid, line, "child")
            if c == p:
                raise MusclemotionError(f":hierarchy makes {kid!r} its own parent (a cycle)",
                                        file=source, line=line)
            if c in parent_of:
                q, qline = parent_of[c]
                qname = "root" if q < 0 else bones[q].name
                raise MusclemotionError(
                    f"bone {kid!r} has two parents: {qname!r} (line {qline}) and "
                    f"{parent_name!r}", file=source, line=line)
            parent_of[c] = (p, line)
            children.setdefault(p, []).append(c)

    order: list[int] = []
    parents: list[int] = []
    new_index: dict[int, int] = {}
    queue = [(-1, c) for c in children.get(-1, [])]
    head = 0
    while head < len(queue):
        p, c = queue[head]
        head += 1
        new_index[c] = len(order)
        order.append(c)
        parents.append(-1 if p < 0 else new_index[p])
        queue.extend((c, g) for g in children.get(c, []))

    if len(order) != len(bones):
        for k, b in enumerate(bones):
            if k in new_index:
                continue
            if k in parent_of:
                raise MusclemotionError(
                    f"bone {b.name!r} is not connected to the root: its chain of parents "
                    "forms a cycle or ends at a bone that has no parent",
                    file=source, line=parent_of[k][1])
            as_parent = [ln for pn, _, ln in hierarchy
                         if pn == b.name or pn.lower() == b.name.lower()]
            if as_parent:
                raise MusclemotionError(f"bone {b.name!r} has children in :hierarchy but is "
                                        "never listed as anyone's child",
                                        file=source, line=as_parent[0])
            raise MusclemotionError(
                f"bone {b.name!r} is not in :hierarchy" if hier_line else
                "no :hierarchy section: the bones are not connected to the root",
                file=source, line=drafts[k].line)
    return [bones[k] for k in order], np.array(parents, dtype=np.int64)


def read_asf(path: str | os.PathLike[str]) -> Skeleton:
    """Read an ASF file (see :func:`parse_asf`); ``Skeleton.source`` is ``path``."""
    with open(path, "rb") as fh:
        data = fh.read()
    return parse_asf(data, source=str(path))


def format_asf(skeleton: Skeleton) -> str:
    """The skeleton as ASF text (v1.10), every number written repr-exact.

    Bones are written breadth-first; the hierarchy lines as read (or, for a skeleton built in
    code, one line per parent); directions as written in the source file when known.
    """
    out: list[str] = ["# ASF written by musclemotion", f":version {skeleton.version or '1.10'}"]
    if skeleton.name:
        out.append(f":name {skeleton.name}")
    u = skeleton.units
    out += [":units", f"  mass {fmt(u.mass)}", f"  length {fmt(u.length)}",
            f"  angle {u.angle}"]
    out += [f"  {k} {v}" for k, v in u.extra]
    if skeleton.documentation:
        out.append(":documentation")
        out.append(skeleton.documentation)
    r = skeleton.root
    out += [":root", f"  order {' '.join(r.order)}", f"  axis {r.axis}",
            "  position " + " ".join(fmt(x) for x in r.position),
            "  orientation " + " ".join(fmt(x) for x in r.orientation), ":bonedata"]
    for b in skeleton.bones:
        out.append("  begin")
        if b.id is not None:
            out.append(f"    id {b.id}")
        d = b.direction if b.direction_as_written is None else b.direction_as_written
        out += [f"    name {b.name}", "    direction " + " ".join(fmt(x) for x in d),
                f"    length {fmt(b.length)}",
                "    axis " + " ".join(fmt(x) for x in b.axis) + f" {b.axis_order}"]
        if b.dof:
            out.append("    dof " + " ".join(b.dof))
            lim = np.asarray(b.limits, dtype=np.float64).reshape(len(b.dof), 2)
            for k, (lo, hi) in enumerate(lim):
                out.append(("    limits " if k == 0 else "           ")
                           + f"({fmt(lo)} {fmt(hi)})")
        if b.bodymass is not None:
            out.append(f"    bodymass {fmt(b.bodymass)}")
        if b.cofmass is not None:
            out.append(f"    cofmass {fmt(b.cofmass)}")
        out.append("  end")
    out += [":hierarchy", "  begin"]
    hier = skeleton.hierarchy or _hierarchy_from_parents(skeleton)
    out += [f"    {p} {' '.join(c)}".rstrip() for p, c in hier]
    out.append("  end")
    if skeleton.skin:
        out.append(":skin")
        out += [f"  {s}" for s in skeleton.skin]
    return "\n".join(out) + "\n"


def _hierarchy_from_parents(skeleton: Skeleton) -> tuple[tuple[str, tuple[str, ...]], ...]:
    kids: dict[str, list[str]] = {}
    names = skeleton.bone_names
    for b, p in zip(names, skeleton.parents, strict=True):
        kids.setdefault("root" if p < 0 else names[int(p)], []).append(b)
    return tuple((p, tuple(c)) for p, c in kids.items())


def write_asf(skeleton: Skeleton, path: str | os.PathLike[str]) -> None:
    """Write ``skeleton`` as an ASF file at ``path`` (atomically: temp file + rename)."""
    text = format_asf(skeleton)
    with atomic_open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text)  # type: ignore[attr-defined]
