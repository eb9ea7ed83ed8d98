"""Write ``data_samples/sample_images.npz``: six held-out rendered crops with their ground truth (for ``make demo``).

Three wide-FOV (MPI-INF-3DHP-like) and three AGORA-like crops, 128 px, no crop jitter, from seeds no
training or evaluation set uses (20001, 20002). Run: ``python tools/make_sample_images.py``.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from pliks_ref.learn.data import LABEL_KEYS, generate, load_labels

OUT = Path(__file__).resolve().parent.parent / "data_samples" / "sample_images.npz"


def main() -> None:
    parts = []
    with tempfile.TemporaryDirectory() as tmp:
        for preset, seed in (("wide", 20001), ("agora", 20002)):
            path = generate(Path(tmp) / preset, n=3, seed=seed, size=128, presets=(preset,), jitter=False,
                            progress=False)
            lab = load_labels(path)
            lab["images"] = np.load(path / "images.npy")
            parts.append(lab)
    out = {k: np.concatenate([p[k] for p in parts]) for k in ("images",) + LABEL_KEYS}
    np.savez_compressed(OUT, **out)
    print(f"wrote {OUT} ({OUT.stat().st_size / 1e3:.0f} kB): " + ", ".join(f"{k} {list(v.shape)}" for k, v in out.items()))


if __name__ == "__main__":
    main()
