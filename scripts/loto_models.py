"""Train and keep the leave-one-tile-out models of the shipped 2-class recipe.

    python scripts/loto_models.py --out ~/.cache/vinemap-loto     # one NAME.npz per held-out tile

For each of the four training tiles, ``NAME.npz`` is the shipped recipe
(``scripts/train_default_models.py``) trained on the *other* three tiles, so
anything scored on tile NAME with it (``scripts/rows_eval.py``) is scored on
pixels the model never saw.  Takes a few minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("VINEMAP_DATA", ROOT.parent / "shared" / "data" / "pnoa"))
sys.path.insert(0, str(ROOT / "scripts"))


def main() -> int:
    from train_default_models import RECIPE

    from vinemap.io.image import read_mask, read_tile
    from vinemap.errors import ModelError
    from vinemap.io.model import load_model, save_model
    from vinemap.training import TrainingTile, train_model

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--classes", type=int, default=2, choices=(2, 4))
    ap.add_argument("--windows", type=int, nargs="+", default=None, help="override the recipe's windows (px)")
    a = ap.parse_args()
    from map_eval import PHOTOMETRIC, training_tiles

    read = []
    for mpath in sorted((DATA / "train").glob("*_mask.png")):
        name = mpath.name[: -len("_mask.png")]
        tile = read_tile(mpath.with_name(f"{name}.png"))
        read.append((name, tile, read_mask(mpath, tile.image.shape[:2])))
    tiles = [TrainingTile(n, None, m) for n, _, m in read]
    if not tiles:
        print(f"no training tiles in {DATA / 'train'} (set VINEMAP_DATA)", file=sys.stderr)
        return 1
    a.out.mkdir(parents=True, exist_ok=True)
    for i, held in enumerate(tiles):
        path = a.out / f"{held.name}.npz"
        if path.exists():
            try:
                if (load_model(path).photometric is not None) == PHOTOMETRIC:
                    print(f"{path}: exists, kept", flush=True)
                    continue
                print(f"{path}: trained by another recipe (photometric normalisation); training it again")
            except ModelError as exc:  # e.g. an older model format: train it again
                print(f"{path}: {exc}; training it again", flush=True)
        recipe = dict(RECIPE, windows=tuple(a.windows)) if a.windows else RECIPE
        # the shipped recipe: the tiles normalised onto the training tiles' light (as map_eval.py trains)
        train, ref = training_tiles([r for j, r in enumerate(read) if j != i], RECIPE["descriptor"], PHOTOMETRIC)
        model, _ = train_model(train, n_classes=a.classes, gsd=0.25, photometric=ref, **recipe)
        save_model(model, path, overwrite=True)
        print(f"{path}: trained without {held.name}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
