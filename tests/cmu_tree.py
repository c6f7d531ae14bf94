"""Shared CMU files put in the site's layout (``subjects/SS/SS.asf``, ``SS_TT.amc``) in a
temporary folder, for the fetch mirror and the batch tests (never into the repository)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

VIS = "cmu-via-Visdoom-mocapPlayer"
#: site path -> shared file: the shorter shared CMU takes (141..597 frames)
CMU_TREE = {
    "subjects/02/02.asf": "cmu-via-FZzzz-AMCParser/walk.asf",
    "subjects/02/02_01.amc": f"{VIS}/02_01_walk.amc",
    "subjects/07/07.asf": f"{VIS}/07-walk.asf",
    "subjects/07/07_01.amc": f"{VIS}/07_01-walk.amc",
    "subjects/07/07_05.amc": f"{VIS}/07_05-walk.amc",
    "subjects/08/08.asf": "cmu-via-Wuhao1627003-15464-Mini2/08.asf",
    "subjects/08/08_04.amc": "cmu-via-Wuhao1627003-15464-Mini2/08_04.amc",
    "subjects/09/09.asf": f"{VIS}/09-run.asf",
    "subjects/09/09_06.amc": f"{VIS}/09_06-run.amc",
    "subjects/11/11.asf": "cmu-via-fairmotion/11.asf",
    "subjects/11/11_01.amc": "cmu-via-fairmotion/11_01.amc",
}


def build_cmu_tree(asfamc_dir: Path, root: Path, *, link: bool = True,
                   only: tuple[str, ...] | None = None) -> Path:
    """Put :data:`CMU_TREE` (or the subjects in ``only``, e.g. ``("02", "07")``) under
    ``root``, as symbolic links (``link``) or copies; returns ``root``."""
    for rel, src in CMU_TREE.items():
        if only is not None and rel.split("/")[1] not in only:
            continue
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        if link:
            os.symlink(asfamc_dir / src, root / rel)
        else:
            shutil.copyfile(asfamc_dir / src, root / rel)
    return root
