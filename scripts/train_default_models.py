"""Train the shipped default models on the four real PNOA training tiles.

    python scripts/train_default_models.py            # vinemap/data/vineyard-{2,4}class.npz + traversability.npz
    python scripts/train_default_models.py --fusion-only --cache DIR   # only the traversability stage

The traversability stage (``vinemap/traversability.py``) is trained on the
features of every tile computed with a 2-class SVM trained on the *other*
three (kept in ``--cache``, shared with ``scripts/map_eval.py``), and is
bound to the shipped 2-class SVM by its fingerprint.

Equivalent to ``vinemap train`` on every ``train/NAME.png:train/NAME_mask.png``
pair of ``$VINEMAP_DATA`` (default ``../shared/data/pnoa``) with the recipe
below, which was chosen by leave-one-tile-out evaluation (``scripts/loto.py``;
figures in the README).  The block tables (the paper's Tables 1 and 3) are
written to ``results/``.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("VINEMAP_DATA", ROOT.parent / "shared" / "data" / "pnoa"))

RECIPE = {
    "descriptor": "by-colour",
    "windows": (48,),
    "stride": 16,
    "purity": 0.75,
    "max_per_class": 600,
    "smooth_sigma": 16.0,
    "seed": 0,
}


def train_fusion(cache: Path) -> None:
    """The shipped traversability stage: the threshold and rule settings chosen on all four tiles by
    ``map_eval.nested_choice`` (each tile in turn scored with a stage fitted on the other three), then the
    stage fitted on the four tiles' samples (and their copies under another light)."""
    import numpy as np

    from map_eval import FUSION_COPIES, fold_samples, load_tiles, nested_choice
    from vinemap.io.model import default_model_path, load_model
    from vinemap.traversability import fit_fusion, save_traversability, svm_fingerprint, default_traversability_path

    tiles = load_tiles()
    samples = fold_samples(cache, tiles, None)
    recipe, table = nested_choice(cache, tiles, None, samples)
    Xs, ys = zip(*samples.values())
    shipped = load_model(default_model_path(2))
    fus = fit_fusion(np.concatenate(Xs), np.concatenate(ys), recipe=recipe, svm_sha256=svm_fingerprint(shipped),
                     info={"training": {"tiles": [n for n, _, _ in tiles], "features_from": "leave-one-tile-out SVMs",
                                        "copies_under_another_light": FUSION_COPIES},
                           "chosen": {"threshold": recipe["threshold"], "ground_luminance": recipe["ground"]["luminance"],
                                      "track_contrast": recipe["tracks"]["contrast"],
                                      "structures": recipe["structures"]}})
    path = save_traversability(fus, default_traversability_path(), overwrite=True)
    print(f"{path}: {len(fus.ensemble.roots)} trees, {fus.ensemble.feature.size} nodes; chosen "
          f"{fus.info['chosen']}")


def main() -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", type=Path, default=ROOT / ".cache" / "loto", help="folder for the held-out SVMs")
    ap.add_argument("--fusion-only", action="store_true", help="keep the SVMs, train the traversability stage")
    a = ap.parse_args()
    if a.fusion_only:
        a.cache.mkdir(parents=True, exist_ok=True)
        train_fusion(a.cache)
        return 0
    from map_eval import PHOTOMETRIC, load_tiles, training_tiles
    from vinemap.io.model import default_model_path, save_model
    from vinemap.training import train_model

    if not sorted((DATA / "train").glob("*_mask.png")):
        print(f"no training tiles in {DATA / 'train'} (set VINEMAP_DATA)", file=sys.stderr)
        return 1
    tiles, ref = training_tiles(load_tiles(), RECIPE["descriptor"], normalise=PHOTOMETRIC)
    (ROOT / "results").mkdir(exist_ok=True)
    for n_classes in (2, 4):
        model, report = train_model(tiles, n_classes=n_classes, gsd=0.25, photometric=ref, **RECIPE)
        path = save_model(model, default_model_path(n_classes), overwrite=True)
        (ROOT / "results" / f"blocks-{n_classes}class.json").write_text(json.dumps(
            {"model": path.name, "recipe": {**RECIPE, "windows": list(RECIPE["windows"])},
             "hyperparameters": model.info["hyperparameters"],
             "n_support_vectors": int(model.svm.support_vectors.shape[0]), **report}, indent=1) + "\n")
        print(f"{path}: {model.svm.support_vectors.shape[0]} support vectors, "
              f"C={model.info['hyperparameters']['C']}, gamma={model.info['hyperparameters']['gamma']:.4g}, "
              f"held-out block accuracy {report['test_accuracy']:.3f}")
    a.cache.mkdir(parents=True, exist_ok=True)
    train_fusion(a.cache)
    return 0


if __name__ == "__main__":
    sys.exit(main())
