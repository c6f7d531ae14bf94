"""One take of a batch: the task a Dask worker runs.

:func:`process_take` reads the take, runs the same pipeline as the single-take commands
(:func:`musclemotion.muscles.muscle_states` behind ``musclemotion muscles``, and
:func:`musclemotion.kinematics.forward_kinematics` + the joint positions ``convert``
writes), and writes ``DATASET/muscles/subject=S/TAKE.parquet`` and
``DATASET/joints/subject=S/TAKE.parquet``.  Each file is written under a temporary name in
a folder outside the dataset, then renamed into place, so running a task twice (a worker
that died and was replaced) only replaces a file by an equal one.  Every file carries in
its Parquet metadata (key ``musclemotion``) the sha256 of both inputs, the options and the
take's row of ``takes.parquet``: a later run with the same inputs and options skips the
take.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from ..errors import MusclemotionError
from .inputs import TakeInput

#: the tables a batch can write (``--what``)
KINDS = ("muscles", "joints")
META_KEY = b"musclemotion"


@dataclass(frozen=True)
class BatchOptions:
    """What a batch computes: ``what`` (of :data:`KINDS`), ``frames`` (a 0-based half-open
    ``(start, stop)``, either ``None``; ``None`` = every frame) and ``fps`` (``None`` = 120,
    as CMU)."""

    what: tuple[str, ...] = KINDS
    frames: tuple[int | None, int | None] | None = None
    fps: float | None = None

    def as_dict(self) -> dict[str, object]:
        """JSON-ready options, with the package version (results may change with it)."""
        from .. import __version__

        return {"what": list(self.what), "frames": None if self.frames is None
                else list(self.frames), "fps": self.fps, "musclemotion": __version__}


def output_path(dataset: Path, kind: str, take: TakeInput) -> Path:
    """``DATASET/KIND/subject=S/TAKE.parquet``."""
    return dataset / kind / f"subject={take.subject}" / f"{take.take}.parquet"


def _sha256(path: str) -> str:
    from ..fetch.cache import sha256_file

    return sha256_file(path)


def _stored(path: Path) -> dict[str, object] | None:
    """The ``musclemotion`` metadata of an output file, or ``None``."""
    import pyarrow.parquet as pq

    try:
        meta = pq.read_schema(path).metadata or {}
        return json.loads(meta[META_KEY])
    except (OSError, KeyError, ValueError, TypeError):
        return None


def _publish(tmp: Path, final: Path) -> None:
    """Rename a finished temporary file into the dataset."""
    final.parent.mkdir(parents=True, exist_ok=True)
    os.replace(tmp, final)


def _row(take: TakeInput, **values: object) -> dict[str, object]:
    row: dict[str, object] = {"subject": take.subject, "take": take.take, "asf": take.asf,
                              "amc": take.amc, "asf_sha256": None, "amc_sha256": None,
                              "frames": None, "fps": None, "duration_s": None,
                              "status": "failed", "error": None, "seconds": None,
                              "skipped": False, "options": None}
    row.update(values)
    return row


def _tables(take: TakeInput, options: BatchOptions):  # noqa: ANN202 (dict of pyarrow tables)
    """The take's tables (pyarrow), and the frames and fps they cover."""
    import numpy as np
    import pyarrow as pa

    from ..acclaim import read_amc, read_asf
    from ..export.positions import joint_columns
    from ..export.tables import muscle_arrow_table
    from ..kinematics.forward import forward_kinematics
    from ..muscles import muscle_states

    skeleton = read_asf(take.asf)
    motion = read_amc(take.amc, skeleton, fps=120.0 if options.fps is None else options.fps)
    frames = None if options.frames is None else slice(*options.frames)
    index = np.arange(motion.n_frames) if frames is None else np.arange(motion.n_frames)[frames]
    if len(index) == 0:
        raise MusclemotionError(f"--frames selects no frames (the motion has "
                                f"{motion.n_frames})", file=take.amc)
    out = {}
    if "muscles" in options.what:
        states = muscle_states(skeleton, motion, frames=frames)
        table = muscle_arrow_table(states.to_columns(), take.amc)
        name = pa.array(np.full(table.num_rows, take.take, dtype=object), type=pa.string())
        out["muscles"] = table.add_column(0, "take", name)
    if "joints" in options.what:
        selected = motion if frames is None else motion.select(frames)
        poses = forward_kinematics(skeleton, selected, units="m")
        cols = joint_columns(poses, index / motion.fps)
        n = len(cols["frame"])
        arrays = [pa.array(np.full(n, take.take, dtype=object), type=pa.string())]
        arrays += [pa.array(cols["joint"].tolist(), type=pa.string()) if k == "joint"
                   else pa.array(cols[k]) for k in cols]
        out["joints"] = pa.Table.from_arrays(arrays, names=["take", *cols])
    return out, len(index), motion.fps


def process_take(take: TakeInput, options: BatchOptions, dataset: str,
                 tmp_dir: str) -> dict[str, object]:
    """Run one take into ``dataset`` (temporary files in ``tmp_dir``, a folder outside the
    dataset on the same file system).  Returns the take's row of ``takes.parquet``:
    ``status`` ``"ok"`` (``skipped`` when the outputs were already there for the same
    inputs and options) or ``"failed"`` with the one-line ``error``.  Never raises for a
    bad take."""
    import pyarrow.parquet as pq

    t0 = time.perf_counter()
    root = Path(dataset)
    opts = options.as_dict()
    finals = {k: output_path(root, k, take) for k in options.what}
    try:
        if take.error is not None or take.asf is None:
            raise MusclemotionError(take.error or "no skeleton", file=take.amc)
        sha = {"asf_sha256": _sha256(take.asf), "amc_sha256": _sha256(take.amc)}
        stored = [_stored(p) if p.exists() else None for p in finals.values()]
        if all(s is not None and s.get("inputs") == sha and s.get("options") == opts
               for s in stored):
            return {**stored[0]["row"], "asf": take.asf, "amc": take.amc, "skipped": True,
                    "seconds": 0.0}
        tables, n_frames, fps = _tables(take, options)
        row = _row(take, **sha, frames=n_frames, fps=fps, duration_s=n_frames / fps,
                   status="ok", options=json.dumps(opts, sort_keys=True))
        row["seconds"] = time.perf_counter() - t0
        meta = json.dumps({"inputs": sha, "options": opts, "row": row}).encode()
        Path(tmp_dir).mkdir(parents=True, exist_ok=True)
        for kind, table in tables.items():
            table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                                   META_KEY: meta})
            tmp = Path(tmp_dir) / f"{kind}-{take.subject}-{take.take}-{uuid.uuid4().hex}.parquet"
            try:
                pq.write_table(table, tmp)
                _publish(tmp, finals[kind])
            finally:
                with contextlib.suppress(FileNotFoundError):
                    tmp.unlink()
        return row
    except Exception as exc:  # noqa: BLE001 (a failed take is a row; the others go on)
        if isinstance(exc, MusclemotionError):
            error = exc.one_line()
        else:
            error = f"{take.amc}: internal error: {type(exc).__name__}: {exc}".splitlines()[0]
        for p in finals.values():                  # no stale outputs of a failed take
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
        return _row(take, error=error, seconds=time.perf_counter() - t0,
                    options=json.dumps(opts, sort_keys=True))
