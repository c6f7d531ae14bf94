"""Which shared ASF goes with which shared AMC (for every test that needs real data).

The pairing follows the folder and CMU subject number of ``shared/data/asfamc/MANIFEST.tsv``,
with the exceptions spelled out: ``cmu-via-cvikramk-TimeGAN/02.asf`` is a 6-bone lower-body
subset of CMU 02, so the two CMU 02 walks use ``cmu-via-FZzzz-AMCParser/walk.asf`` (CMU 02.asf
plus a comment line); HDM05 takes pair by the actor code in the name; the re-interpolated
``131_04-dance-bq-N20.amc`` (contains NaN) goes with ``131-dance.asf``.

Use from a test module: ``from shared_pairs import amc_pairs, asf_files``.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import NamedTuple

#: AMC file -> ASF file, both relative to ``shared/data/asfamc``
PAIRS: dict[str, str] = {
    "cmu-via-cyrochak-CSCI-4611/05_02.amc": "cmu-via-cyrochak-CSCI-4611/05.asf",
    "cmu-via-cyrochak-CSCI-4611/05_10.amc": "cmu-via-cyrochak-CSCI-4611/05.asf",
    "cmu-via-cyrochak-CSCI-4611/143_35.amc": "cmu-via-cyrochak-CSCI-4611/143.asf",
    "cmu-via-cyrochak-CSCI-4611/17_10.amc": "cmu-via-cyrochak-CSCI-4611/17.asf",
    "cmu-via-cyrochak-CSCI-4611/18_15.amc": "cmu-via-cyrochak-CSCI-4611/18.asf",
    "cmu-via-cyrochak-CSCI-4611/55_27.amc": "cmu-via-cyrochak-CSCI-4611/55.asf",
    "cmu-via-cyrochak-CSCI-4611/90_30.amc": "cmu-via-cyrochak-CSCI-4611/90.asf",
    "cmu-via-laneenget-ants-can-dance/60_08.amc": "cmu-via-laneenget-ants-can-dance/60.asf",
    "cmu-via-laneenget-ants-can-dance/61_09.amc": "cmu-via-laneenget-ants-can-dance/61.asf",
    "cmu-via-Visdoom-mocapPlayer/07_05-walk.amc": "cmu-via-Visdoom-mocapPlayer/07-walk.asf",
    "cmu-via-Visdoom-mocapPlayer/07_01-walk.amc": "cmu-via-Visdoom-mocapPlayer/07-walk.asf",
    "cmu-via-Visdoom-mocapPlayer/09_06-run.amc": "cmu-via-Visdoom-mocapPlayer/09-run.asf",
    "cmu-via-Visdoom-mocapPlayer/131_04-dance.amc": "cmu-via-Visdoom-mocapPlayer/131-dance.asf",
    "cmu-via-Visdoom-mocapPlayer/135_06-martialArts.amc":
        "cmu-via-Visdoom-mocapPlayer/135-martialArts.asf",
    "cmu-via-Visdoom-mocapPlayer/02_01_walk.amc": "cmu-via-FZzzz-AMCParser/walk.asf",
    "cmu-via-shreyabhaumik-CSCI520/131_04-dance-bq-N20.amc":
        "cmu-via-Visdoom-mocapPlayer/131-dance.asf",
    "cmu-via-fairmotion/01_01.amc": "cmu-via-fairmotion/01.asf",
    "cmu-via-fairmotion/11_01.amc": "cmu-via-fairmotion/11.asf",
    "cmu-via-Wuhao1627003-15464-Mini2/08_04.amc": "cmu-via-Wuhao1627003-15464-Mini2/08.asf",
    "cmu-via-FZzzz-AMCParser/walk_01.amc": "cmu-via-FZzzz-AMCParser/walk.asf",
    "nonstd-endorphin-via-zumpchke-amcparser/walking.amc":
        "nonstd-endorphin-via-zumpchke-amcparser/skeleton.asf",
    "nonstd-via-UomoCaffeLatte-PyAsfAmc/test.amc": "nonstd-via-UomoCaffeLatte-PyAsfAmc/test.asf",
}
_HDM = "hdm05-via-zhangchi8620-JointLearning-HDM05"
for _amc in ("HDM_bd_throwBasketball_001_120", "HDM_tr_throwBasketball_012_120",
             "HDM_bd_rotateArmsBothBackward1Reps_001_120", "HDM_bd_grabHighR_001_120",
             "HDM_bd_jogLeftCircle4StepsRstart_001_120", "HDM_bd_hopBothLegs1hops_001_120",
             "HDM_bd_kickLFront1Reps_001_120", "HDM_bd_elbowToKnee1RepsLelbowStart_001_120"):
    PAIRS[f"{_HDM}/{_amc}.amc"] = f"{_HDM}/HDM_{_amc.split('_')[1]}.asf"

#: AMC files that hold NaN values (rejected unless ``allow_nan``)
HAS_NAN = frozenset({"cmu-via-shreyabhaumik-CSCI520/131_04-dance-bq-N20.amc"})


class Pair(NamedTuple):
    """One motion with its skeleton: paths, the frame count the MANIFEST gives, NaN flag."""

    asf: Path
    amc: Path
    frames: int
    has_nan: bool

    @property
    def id(self) -> str:
        return self.amc.name


def manifest(asfamc_dir: Path) -> list[dict[str, str]]:
    """The rows of ``MANIFEST.tsv``."""
    with open(asfamc_dir / "MANIFEST.tsv", newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh, delimiter="\t"))


def amc_pairs(asfamc_dir: Path) -> list[Pair]:
    """Every shared AMC with its ASF, in MANIFEST order (fails if the MANIFEST lists an AMC
    the table above does not pair, so a new file cannot go untested)."""
    out = []
    for row in manifest(asfamc_dir):
        f = row["file"]
        if not f.endswith(".amc"):
            continue
        if f not in PAIRS:
            raise KeyError(f"tests/shared_pairs.py: no ASF paired with {f}")
        out.append(Pair(asfamc_dir / PAIRS[f], asfamc_dir / f, int(row["frames"]),
                        f in HAS_NAN))
    return out


def asf_files(asfamc_dir: Path) -> list[Path]:
    """Every shared ASF, in MANIFEST order."""
    return [asfamc_dir / r["file"] for r in manifest(asfamc_dir) if r["file"].endswith(".asf")]


def amc_pairs_if_present() -> list[Pair]:
    """:func:`amc_pairs` of the shared data set (``conftest.shared_root()``), or ``[]``
    when it is absent -- for parametrising tests at import time (they then have no cases
    and the suite says the data set was missing through the fixtures' skips)."""
    from conftest import shared_root

    d = shared_root() / "data" / "asfamc"
    return amc_pairs(d) if (d / "MANIFEST.tsv").is_file() else []
