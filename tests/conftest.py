"""Shared fixtures.  Real-tile tests find the PNOA tiles through VINEMAP_DATA."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("VINEMAP_DATA", ROOT.parent / "shared" / "data" / "pnoa"))
SAMPLE = ROOT / "vinemap" / "data" / "sample_tile.png"
SAMPLE_MASK = ROOT / "vinemap" / "data" / "sample_tile_mask.png"
#: the georeference sidecars build writes beside every picture and the PGM
SIDECARS = (".pgw", ".wld", ".prj", ".aux.xml")


def map_folder_names(yaml_path) -> list[str]:
    """The names a built map's folder should hold: the YAML, the files it names and their sidecars."""
    from vinemap.io.mapfile import map_files

    files = map_files(yaml_path)
    names = {Path(yaml_path).name} | {p.name for p in files.values()}
    for kind, p in files.items():
        if p.suffix in (".png", ".pgm"):
            stem = p.name[: -len(p.suffix)]
            names |= {stem + (".pgw" if p.suffix == ".png" else ".wld"), stem + ".prj", p.name + ".aux.xml"}
    return sorted(names)


@pytest.fixture(scope="session")
def pnoa_dir() -> Path:
    """Folder of the real PNOA training tiles; skips when absent."""
    train = DATA / "train"
    if not (train / "pnoa_0345_6-4_0.png").is_file():
        pytest.skip(f"real PNOA tiles not found in {train} (set VINEMAP_DATA to the folder holding train/)")
    return DATA


@pytest.fixture(scope="session")
def loto_cache(tmp_path_factory) -> Path:
    """One folder for the held-out SVMs that scripts/map_eval.py and scripts/rows_eval.py train."""
    return tmp_path_factory.mktemp("loto_cache")


@pytest.fixture(scope="session")
def sample_image() -> np.ndarray:
    from vinemap.io.image import read_tile

    return read_tile(SAMPLE).image


@pytest.fixture(scope="session")
def small_model():
    """A small 2-class model trained on blocks of the shipped sample tile (fast)."""
    from vinemap.descriptors import pixel_bins
    from vinemap.io.image import read_mask, read_tile
    from vinemap.training import TrainingTile, train_model

    tile = read_tile(SAMPLE)
    mask = read_mask(SAMPLE.with_name("sample_tile_mask.png"), tile.image.shape[:2])
    tt = TrainingTile("sample", pixel_bins(tile.image, "by-colour"), mask)
    model, _ = train_model([tt], windows=(32,), stride=24, max_per_class=150, C=10.0, gamma=20.0)
    return model


from hypothesis import settings  # noqa: E402

# property tests are part of CI: the same examples every run
settings.register_profile("vinemap", derandomize=True, deadline=None)
settings.load_profile("vinemap")
