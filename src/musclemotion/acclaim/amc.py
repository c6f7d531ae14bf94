"""Read and write Acclaim AMC motion files, all frames at once.

Header: ``#`` comment lines, ``:FULLY-SPECIFIED``, ``:DEGREES`` / ``:RADIANS`` (neither: the
skeleton's ``:units angle``) and ``:FORCE-ALL-JOINTS-BE-3DOF``.  Then frames: a frame number
(an integer alone on its line, strictly increasing; gaps are kept and reported as a
warning) followed by one line per bone, ``name v1 v2 ...``, bones in any order, ``#``
comment lines anywhere.

``:FORCE-ALL-JOINTS-BE-3DOF`` (written by the CMU/USC ``mocapPlayer``): every bone with a
``dof`` line also carries the rotations its ``dof`` line lacks, so the values of such a bone
are its ``dof`` tokens in ASF order followed by the missing ones of ``rx ry rz`` in that
order (``dof rx rz`` -> ``rx rz ry``; ``dof rx`` -> ``rx ry rz``), which is what
``mocapPlayer``'s ``enableAllRotationalDOFs`` does.  :attr:`Motion.channels` lists exactly
those, in that (file) order, so the file writes back as it was read.  Their order is not
the order of rotation: ``mocapPlayer`` composes every bone's rotation in fixed x, y, z
order (``Rz @ Ry @ Rx``), so that is what such a file's numbers mean, and
:func:`~musclemotion.kinematics.forward_kinematics` composes them so when
:attr:`Motion.force_all_3dof` is set (``dof rx rz`` read as ``rx rz ry`` is
``Rz @ Ry @ Rx``, not ``Ry @ Rz @ Rx``).  The root keeps its ``order`` channels.

Parsing is vectorised: the body is scanned as one byte array (token starts, line
boundaries), bone names are read as a byte matrix and mapped through a dict of the few
distinct names, the value tokens are converted in bulk from the bytes
(:func:`~._text.decimal_tokens`, exactly ``float()``'s result; the few tokens it does not
take, e.g. ``inf``, go through ``float()``) and scattered into ``values[F, C]``; counts
are checked with ``bincount``.  There is no Python loop over frames, lines or tokens on the
success path (the text is split into Python tokens only on error paths, which locate the
exact offending line).
"""

from __future__ import annotations

import itertools
import operator
import os
import re
from collections.abc import Callable
from typing import NoReturn

import numpy as np

from ..atomic import atomic_open
from ..errors import InputWarning, MusclemotionError
from ..motion import Motion
from ..skeleton import Skeleton
from ._text import (
    as_bytes,
    check_text,
    decimal_tokens,
    decode,
    has_lone_cr,
    normalise_newlines,
    token_columns,
)

_COMMENT_LINE = re.compile(rb"(?m)^[ \t\x0b\x0c]*#[^\n]*")
_ROT = ("rx", "ry", "rz")


def motion_layout(skeleton: Skeleton, force_all_3dof: bool = False
                  ) -> tuple[tuple[str, ...], tuple[tuple[str, ...], ...]]:
    """Bone names carrying values and each one's channel names, in :class:`Motion` order.

    ``("root", *bones with dofs breadth-first)`` and, for each, its dof tokens (the root's
    ``order`` lower-cased); under ``force_all_3dof`` a bone's missing rotations are appended
    (see the module docstring).
    """
    names = ["root"]
    dofs: list[tuple[str, ...]] = [tuple(t.lower() for t in skeleton.root.order)]
    for b in skeleton.bones:
        if not b.dof:
            continue
        d = tuple(b.dof)
        if force_all_3dof:
            d = d + tuple(r for r in _ROT if r not in d)
        names.append(b.name)
        dofs.append(d)
    return tuple(names), tuple(dofs)


def _parse_header(text: bytes, source: str) -> tuple[int, int, dict[str, object]]:
    """Read the header lines. Returns (byte offset of the first frame line, its 0-based line
    index, header info)."""
    info: dict[str, object] = {"comments": [], "unit": None, "unit_line": 0,
                               "fully": False, "force": False, "unknown": []}
    pos = 0
    lineno = 0
    n = len(text)
    while pos < n:
        end = text.find(b"\n", pos)
        if end < 0:
            end = n
        line = text[pos:end]
        s = line.strip()
        if not s:
            pass
        elif s.startswith(b"#"):
            info["comments"].append(decode(line.lstrip()[1:]))  # type: ignore[union-attr]
        elif s.startswith(b":"):
            kw = s.split()[0].upper()
            if kw in (b":DEGREES", b":RADIANS"):
                unit = "deg" if kw == b":DEGREES" else "rad"
                if info["unit"] is not None and info["unit"] != unit:
                    raise MusclemotionError(
                        f"both :DEGREES and :RADIANS given (first at line {info['unit_line']})",
                        file=source, line=lineno + 1)
                info["unit"], info["unit_line"] = unit, lineno + 1
            elif kw == b":FULLY-SPECIFIED":
                info["fully"] = True
            elif kw == b":FORCE-ALL-JOINTS-BE-3DOF":
                info["force"] = True
            else:
                info["unknown"].append((decode(kw), lineno + 1))  # type: ignore[union-attr]
        else:
            toks = s.split()
            if len(toks) == 1 and toks[0].isdigit():
                return pos, lineno, info
            raise MusclemotionError(
                f"bone line {decode(toks[0])!r} before the first frame number (a frame starts "
                "with its number alone on a line)", file=source, line=lineno + 1)
        pos = end + 1
        lineno += 1
    raise MusclemotionError("no frames: the file has a header but no frame number",
                            file=source, line=lineno)


def parse_amc(data: bytes | str, skeleton: Skeleton, source: str = "<string>", *,
              skip_unknown_bones: bool = False, allow_nan: bool = False,
              fps: float = 120.0) -> Motion:
    """Parse the text of an AMC file for ``skeleton`` into a :class:`Motion` (all frames).

    Args:
        data: the file's bytes (any line endings) or text.
        skeleton: the ASF skeleton the motion belongs to.
        source: name used in error messages, kept as ``Motion.source``.
        skip_unknown_bones: skip lines of bones the skeleton lacks (with a warning) instead
            of rejecting them.
        allow_nan: let ``nan`` values through (``inf`` and overflow are always rejected).
        fps: frame rate in frames per second (AMC files do not store it; CMU is 120).

    Returns:
        ``Motion`` with ``values[F, C]`` float64 (angles in the file's unit, translations and
        ``l`` in ASF length units), channels as in :func:`motion_layout`, int64 frame numbers.

    Raises:
        MusclemotionError: naming ``source`` and the offending line.
    """
    raw = as_bytes(data)
    check_text(raw, source)
    # CR before LF is whitespace to the tokenizer below, so CRLF needs no copy; only
    # lone CRs (old Mac files) are turned into LFs
    text = normalise_newlines(raw) if has_lone_cr(raw) else raw
    start, line0, info = _parse_header(text, source)
    body = text[start:]
    if b"#" in body:  # blank comment lines, keeping their newline so line numbers stay
        body = _COMMENT_LINE.sub(b"", body)
    force = bool(info["force"])
    angle_unit = str(info["unit"] or skeleton.units.angle)

    names, dofs = motion_layout(skeleton, force)
    n_bones = len(names)
    n_expect = np.array([len(d) for d in dofs], dtype=np.int64)
    col0 = np.concatenate([[0], np.cumsum(n_expect)[:-1]]).astype(np.int64)
    channels = tuple((nm, d) for nm, ds in zip(names, dofs, strict=True) for d in ds)
    n_chan = len(channels)

    # --- structure from the bytes: token starts and line boundaries -------------------
    arr = np.frombuffer(body, dtype=np.uint8)
    padded = body + bytes(24)  # zeros for the 8-byte gathers of names and numbers
    nonws = arr > 32  # check_text left no control bytes but TAB LF VT FF CR
    tok_start = np.flatnonzero(nonws[1:] & ~nonws[:-1]) + 1
    if len(arr) and nonws[0]:
        tok_start = np.concatenate(([0], tok_start))
    line_start = np.concatenate(([0], np.flatnonzero(arr == 10) + 1))
    n_lines = len(line_start)
    first_tok = np.searchsorted(tok_start, line_start)  # index of each line's first token
    counts = np.diff(np.append(first_tok, len(tok_start)))  # tokens per line
    split_cache: list[list[bytes]] = []

    def all_tokens() -> list[bytes]:
        """Every token as bytes (only error paths and unusual numbers need them)."""
        if not split_cache:
            split_cache.append(body.split())  # split() whitespace = bytes <= 32 here
            if len(split_cache[0]) != len(tok_start):  # pragma: no cover - invariant
                raise AssertionError("token scan disagrees with bytes.split()")
        return split_cache[0]

    def lineno(li: np.ndarray | int) -> int:
        return int(line0 + li + 1)

    # frame lines: one token, all digits
    single = np.flatnonzero(counts == 1)
    single_tok = _token_list(padded, tok_start[first_tok[single]])
    is_digit = np.fromiter(map(bytes.isdigit, single_tok), dtype=bool, count=len(single))
    frame_lines = single[is_digit]
    frame_toks = list(itertools.compress(single_tok, is_digit.tolist()))
    try:
        frame_numbers = np.array(list(map(int, frame_toks)), dtype=np.int64)
    except OverflowError:
        big = next(k for k, t in enumerate(frame_toks) if len(t) > 18)
        raise MusclemotionError(f"frame number {decode(frame_toks[big])} is too large",
                                file=source, line=lineno(frame_lines[big])) from None
    n_frames = len(frame_lines)
    steps = np.diff(frame_numbers)
    if (steps <= 0).any():
        k = int(np.argmax(steps <= 0)) + 1
        raise MusclemotionError(
            f"frame number {frame_numbers[k]} does not increase (previous frame is "
            f"{frame_numbers[k - 1]})", file=source, line=lineno(frame_lines[k]))
    is_frame = np.zeros(n_lines, dtype=bool)
    is_frame[frame_lines] = True

    # --- bone lines: name -> bone index via a dict of the few distinct names ----------
    bone_lines = np.flatnonzero((counts > 0) & ~is_frame)
    n_bl = len(bone_lines)
    name_mat = _name_matrix(padded, tok_start[first_tok[bone_lines]])  # [n_bl, W] bytes

    def line_name(k: int) -> bytes:
        return name_mat[k].tobytes().rstrip(b"\0")

    per = n_bl // n_frames
    if (per * n_frames == n_bl and per > 0 and bone_lines[0] == frame_lines[0] + 1
            and (np.diff(frame_lines) == per + 1).all()
            and (name_mat.reshape(n_frames, per, -1) == name_mat[None, :per]).all()):
        periodic = True  # every frame lists the same bones in the same order
        distinct = [line_name(k) for k in range(per)]
        uid = np.tile(np.arange(per), n_frames)
    else:
        periodic = False
        rows = np.ascontiguousarray(name_mat).view(f"V{name_mat.shape[1]}").ravel()
        uniq, first_at, uid = np.unique(rows, return_index=True, return_inverse=True)
        distinct = [line_name(int(k)) for k in first_at]
        uid = uid.ravel()
    exact = {nm.encode("utf-8", "surrogateescape"): k for k, nm in enumerate(names)}
    lower = {k_.lower(): v for k_, v in exact.items()}
    all_bones = {b.name.encode("utf-8", "surrogateescape").lower() for b in skeleton.bones}
    u_bone = np.empty(len(distinct), dtype=np.int64)  # distinct name -> channel-bone index
    for k, nm in enumerate(distinct):
        if nm in exact:
            u_bone[k] = exact[nm]
        elif nm.lower() in lower:
            u_bone[k] = lower[nm.lower()]
        elif nm.lower() in all_bones:
            u_bone[k] = -2  # a bone without dofs: allowed, with no values
        else:
            u_bone[k] = -10 - k  # not in the skeleton
    bone_id = u_bone[uid] if len(distinct) else np.zeros(0, dtype=np.int64)
    line_frame = np.cumsum(is_frame) - 1  # frame index of every line
    n_vals = counts[bone_lines] - 1
    warnings: list[InputWarning] = []
    if (u_bone <= -10).any():
        if not skip_unknown_bones:
            k = int(np.argmax(bone_id <= -10))
            nm = decode(line_name(k))
            if nm.startswith(":"):
                hint = " (keywords belong in the header, before the first frame)"
            elif nm.isdigit():
                hint = " (a frame number must be alone on its line)"
            else:
                hint = " (pass skip_unknown_bones / --skip-unknown-bones to skip such lines)"
            raise MusclemotionError(f"bone {nm!r} is not in the skeleton{hint}",
                                    file=source, line=lineno(bone_lines[k]))
        for k in np.flatnonzero(u_bone <= -10):
            sel = np.flatnonzero(uid == k)
            warnings.append(InputWarning(
                f"skipped {len(sel)} line(s) of bone {decode(distinct[k])!r}, which is not in "
                "the skeleton", file=source, line=lineno(bone_lines[sel[0]])))
    if (u_bone == -2).any():
        bad = (bone_id == -2) & (n_vals != 0)
        if bad.any():
            k = int(np.argmax(bad))
            raise MusclemotionError(
                f"bone {decode(line_name(k))!r} has no dof in the skeleton but {n_vals[k]} "
                "value(s) here", file=source, line=lineno(bone_lines[k]))
    keep = bone_id >= 0
    all_kept = bool(keep.all())
    if not all_kept:
        bone_lines, bone_id, n_vals = bone_lines[keep], bone_id[keep], n_vals[keep]

    # --- counts: right number of values, each bone exactly once per frame -------------
    wrong = n_vals != n_expect[bone_id]
    if wrong.any():
        k = int(np.argmax(wrong))
        b = int(bone_id[k])
        need = int(n_expect[b])
        what = "too few" if n_vals[k] < need else "too many"
        raise MusclemotionError(
            f"{what} values for bone {names[b]!r}: {n_vals[k]} given, {need} expected "
            f"({' '.join(dofs[b])}{', rotations forced to 3' if force and b else ''})",
            file=source, line=lineno(bone_lines[k]))
    row = line_frame[bone_lines]
    key = row * n_bones + bone_id
    seen = np.bincount(key, minlength=n_frames * n_bones).reshape(n_frames, n_bones)
    if (seen > 1).any():
        f, b = np.argwhere(seen > 1)[0]
        dup = bone_lines[key == f * n_bones + b]
        raise MusclemotionError(
            f"bone {names[b]!r} appears twice in frame {frame_numbers[f]} (first at line "
            f"{lineno(dup[0])})", file=source, line=lineno(dup[1]))
    if (seen == 0).any():
        f, b = np.argwhere(seen == 0)[0]
        raise MusclemotionError(f"frame {frame_numbers[f]} has no line for bone {names[b]!r}",
                                file=source, line=lineno(frame_lines[f]))

    # --- values: one conversion pass over the value tokens, one scatter ---------------
    is_val = np.ones(len(tok_start), dtype=bool)
    is_val[first_tok[counts > 0]] = False  # frame numbers and bone names
    if not all_kept:  # tokens of skipped lines
        dropped = np.zeros(n_lines, dtype=bool)
        dropped[bone_lines] = True
        dropped = ~dropped & (counts > 0) & ~is_frame
        is_val &= ~np.repeat(dropped, counts)
    total = int(n_vals.sum())
    val_tok_index = np.flatnonzero(is_val)
    # plain decimals (nearly all) converted in bulk, exactly as float() would; the rest
    # (inf, nan, long numbers, bad tokens) through float() itself
    vals, done = decimal_tokens(padded, tok_start[val_tok_index])
    try:
        if not done.all():
            rest = np.flatnonzero(~done)
            rest_tok = _token_list(padded, tok_start[val_tok_index[rest]])
            if any(b"_" in t for t in rest_tok):  # float() accepts "1_0"; we do not
                raise ValueError
            vals[rest] = np.fromiter(map(float, rest_tok), dtype=np.float64,
                                     count=len(rest))
    except ValueError:
        tokens = all_tokens()
        k = next(k for k, t in enumerate(_pick(tokens, val_tok_index)) if not _is_float(t))
        _raise_value(val_tok_index[k], "is not a number", first_tok, bone_lines, bone_id,
                     names, tokens, source, lineno)
    line_of_val = np.repeat(np.arange(len(bone_lines)), n_vals)
    finite = np.isfinite(vals)
    if not finite.all():
        bad = ~finite & ~np.isnan(vals) if allow_nan else ~finite
        if bad.any():
            k = int(np.argmax(bad))
            tok = int(first_tok[bone_lines[line_of_val[k]]]) + 1 + int(
                k - (np.cumsum(n_vals) - n_vals)[line_of_val[k]])
            kind = ("is NaN (allow_nan / --allow-nan lets NaN through)" if np.isnan(vals[k])
                    else "is infinite or overflows a double")
            _raise_value(tok, kind, first_tok, bone_lines, bone_id, names, all_tokens(),
                         source, lineno)
    values = np.empty((n_frames, n_chan), dtype=np.float64)
    if periodic and all_kept:  # the same column layout in every frame: one column gather
        b0 = bone_id[:per]
        cols = np.concatenate([col0[b] + np.arange(n_expect[b]) for b in b0.tolist()])
        values[:, cols] = vals.reshape(n_frames, -1)
    else:
        offset = np.arange(total) - np.repeat(np.cumsum(n_vals) - n_vals, n_vals)
        values[row[line_of_val], col0[bone_id[line_of_val]] + offset] = vals

    # --- warnings and the result -------------------------------------------------------
    if (steps > 1).any():
        gaps = np.flatnonzero(steps > 1)
        g = int(gaps[0])
        warnings.insert(0, InputWarning(
            f"{len(gaps)} gap(s) in the frame numbers (first: {frame_numbers[g]} -> "
            f"{frame_numbers[g + 1]}); frame numbers kept as written",
            file=source, line=lineno(frame_lines[g + 1])))
    for kw, ln in info["unknown"]:  # type: ignore[attr-defined]
        warnings.append(InputWarning(f"unknown AMC keyword {kw} ignored", file=source,
                                     line=ln))
    first_frame = bone_id[row == 0] if n_frames else bone_id[:0]
    return Motion(values=values, channels=channels, frame_numbers=frame_numbers,
                  angle_unit=angle_unit, fps=float(fps),
                  bone_order=tuple(names[int(b)] for b in first_frame),
                  fully_specified=bool(info["fully"]), force_all_3dof=force,
                  header=tuple(info["comments"]),  # type: ignore[arg-type]
                  warnings=tuple(warnings), source=source)


def _name_matrix(body: bytes, starts: np.ndarray) -> np.ndarray:
    """``[len(starts), W]`` uint8: the token starting at each byte offset, zero-padded (W is
    grown until no token fills it, so every name is complete)."""
    width = 16
    while True:
        cols = token_columns(body, starts, width)  # [W, N], 8-byte gathers
        past = np.zeros(len(starts), dtype=bool)
        for row in cols:  # a loop over the W byte positions
            past |= row <= 32
            np.multiply(row, ~past, out=row)
        if past.all():
            return np.ascontiguousarray(cols.T)
        width *= 4


def _token_list(body: bytes, starts: np.ndarray) -> list[bytes]:
    """The whole tokens starting at byte offsets ``starts`` of ``body``, as bytes."""
    if len(starts) == 0:
        return []
    mat = np.ascontiguousarray(_name_matrix(body, starts))
    return mat.view(f"S{mat.shape[1]}").ravel().tolist()  # 'S' items drop the zero padding


def _pick(tokens: list[bytes], idx: np.ndarray) -> list[bytes]:
    """``[tokens[i] for i in idx]`` at C speed."""
    if len(idx) == 0:
        return []
    if len(idx) == 1:
        return [tokens[int(idx[0])]]
    return list(operator.itemgetter(*idx.tolist())(tokens))


def _raise_value(tok: int, problem: str, first_tok: np.ndarray, bone_lines: np.ndarray,
                 bone_id: np.ndarray, names: tuple[str, ...], tokens: list[bytes], source: str,
                 lineno: Callable[[int], int]) -> NoReturn:
    """Raise the error for value token ``tok`` (its line, bone and position named)."""
    k = int(np.searchsorted(first_tok[bone_lines], tok, side="right")) - 1
    pos = tok - int(first_tok[bone_lines[k]])
    raise MusclemotionError(
        f"{decode(tokens[tok])!r} {problem} (value {pos} of bone {names[int(bone_id[k])]!r})",
        file=source, line=lineno(int(bone_lines[k])))


def _is_float(tok: bytes) -> bool:
    if b"_" in tok:
        return False
    try:
        float(tok)
    except ValueError:
        return False
    return True


def read_amc(path: str | os.PathLike[str], skeleton: Skeleton, *,
             skip_unknown_bones: bool = False, allow_nan: bool = False,
             fps: float = 120.0) -> Motion:
    """Read an AMC file (see :func:`parse_amc`); ``Motion.source`` is ``path``."""
    with open(path, "rb") as fh:
        data = fh.read()
    return parse_amc(data, skeleton, source=str(path), skip_unknown_bones=skip_unknown_bones,
                     allow_nan=allow_nan, fps=fps)


def format_amc(motion: Motion, skeleton: Skeleton) -> str:
    """The motion as AMC text, every value written repr-exact (read back bit for bit).

    Bones per frame in ``motion.bone_order`` (default: root, then bones with dofs
    breadth-first); each bone's values in its channel order.  Header: the motion's comment
    lines, ``:FULLY-SPECIFIED``, ``:FORCE-ALL-JOINTS-BE-3DOF`` if set, ``:DEGREES`` or
    ``:RADIANS``.
    """
    names, _ = motion_layout(skeleton, motion.force_all_3dof)
    order = motion.bone_order or names
    chan_bone = [b for b, _ in motion.channels]
    cols: list[int] = []
    parts: list[str] = []
    for b in order:
        c = [i for i, cb in enumerate(chan_bone) if cb == b]
        if not c:
            continue
        cols.extend(c)
        parts.append(b + " %s" * len(c))
    missing = set(chan_bone) - set(order)
    if missing:
        raise MusclemotionError(f"motion.bone_order lacks bones {sorted(missing)}")
    frame_tpl = "%s\n" + "\n".join(parts) + "\n"
    vals = motion.values[:, cols]
    n_f, n_c = vals.shape
    cells = np.empty((n_f, n_c + 1), dtype=object)
    cells[:, 0] = list(map(str, motion.frame_numbers.tolist()))
    cells[:, 1:] = np.array(list(map(repr, vals.ravel().tolist())),
                            dtype=object).reshape(n_f, n_c)
    head = [f"#{c}" for c in motion.header]
    if motion.fully_specified:
        head.append(":FULLY-SPECIFIED")
    if motion.force_all_3dof:
        head.append(":FORCE-ALL-JOINTS-BE-3DOF")
    head.append(":DEGREES" if motion.angle_unit == "deg" else ":RADIANS")
    return "\n".join(head) + "\n" + (frame_tpl * n_f) % tuple(cells.ravel().tolist())


def write_amc(motion: Motion, skeleton: Skeleton, path: str | os.PathLike[str]) -> None:
    """Write ``motion`` as an AMC file at ``path`` (atomically: temp file + rename)."""
    text = format_amc(motion, skeleton)
    with atomic_open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text)  # type: ignore[attr-defined]
