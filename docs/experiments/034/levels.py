"""Ledger 034: rules for each image's threshold, scored from the maps `imost predict` writes.

For each validation walk W and seed S, predict its test frames with the run's weights and
its config with `threshold = "fixed"` (so the map is not recentred):

    imost predict fixed.toml --weights RUNS/validation-W/imost-embedded/base/seed-S/learner.safetensors \
        --out MAPS/vW-sS WALKS/validation-W/images/<each test frame>

then `python levels.py WALKS MAPS` prints each rule's mIoU (both classes, pooled over a
run's test frames, mean over runs) and per scene. Needs numpy and pillow.
"""
import csv, itertools, os, sys
import numpy as np
from PIL import Image

WALKS, MAPS = sys.argv[1], sys.argv[2]
RUNS = [(w, s) for w in range(5) for s in range(3) if os.path.isdir(f"{MAPS}/v{w}-s{s}")]


def frames(w, s):
    root = f"{WALKS}/validation-{w}"
    for row in csv.DictReader(open(f"{root}/frames.csv")):
        if row["split"] != "test":
            continue
        stem = os.path.basename(row["image"]).rsplit(".", 1)[0]
        scores = np.array(Image.open(f"{MAPS}/v{w}-s{s}/{stem}-traversability.png")).astype(float) / 65535
        truth = np.array(Image.open(f"{root}/{row['mask']}"))
        known = (truth == 255) | (truth == 0)
        yield row["scene"], scores[known], truth[known] == 255, scores.ravel()


def confusion(s, t, threshold):
    p = s >= threshold
    return np.array([np.sum(p & t), np.sum(p & ~t), np.sum(~p & t), np.sum(~p & ~t)])


def miou(c):
    tp, fp, fn, tn = c
    return 0.5 * (tp / max(tp + fp + fn, 1) + tn / max(tn + fn + fp, 1))


def otsu(v, bins=256):
    h, e = np.histogram(v, bins=bins, range=(0, 1))
    c = (e[:-1] + e[1:]) / 2
    w0 = np.cumsum(h); w1 = w0[-1] - w0; m0 = np.cumsum(h * c)
    with np.errstate(all="ignore"):
        between = (m0[-1] * w0 / w0[-1] - m0) ** 2 / (w0 * w1)
    between[~np.isfinite(between)] = -1
    return e[np.argmax(between) + 1]


def otsu_levels(v, bins=64):
    h, e = np.histogram(v, bins=bins, range=(0, 1))
    c = (e[:-1] + e[1:]) / 2; p = h / h.sum()
    P = np.concatenate([[0], np.cumsum(p)]); M = np.concatenate([[0], np.cumsum(p * c)])
    best = (-1, None)
    for cuts in itertools.combinations(range(1, bins), 2):
        b = (0,) + cuts + (bins,)
        score = sum((M[z] - M[a]) ** 2 / (P[z] - P[a]) for a, z in zip(b[:-1], b[1:]) if P[z] > P[a])
        if score > best[0]:
            best = (score, cuts)
    return [e[c] for c in best[1]]


def best_threshold(s, t):
    return max(np.linspace(0, 1.001, 1002), key=lambda x: miou(confusion(s, t, x)))


def candidates(img):
    return otsu_levels(img) + [otsu(img)]


SCENE_SHARE = {}  # each scene's traversable share of the test truth, over the walks


def by_share(img, share):
    return min(candidates(img), key=lambda x: abs((img >= x).mean() - share))


RULES = {
    "otsu (shipped)": lambda sc, s, t, img: np.clip(otsu(img), 0.2, 0.8),
    "fixed 0.2": lambda sc, s, t, img: 0.2,
    "fixed 0.5": lambda sc, s, t, img: 0.5,
    "three-level, lower cut": lambda sc, s, t, img: otsu_levels(img)[0],
    "three-level, upper cut": lambda sc, s, t, img: otsu_levels(img)[1],
    "cut chosen by the scene's true share": lambda sc, s, t, img: np.clip(by_share(img, SCENE_SHARE[sc]), 0.2, 0.8),
    "best of the three cuts (truth)": lambda sc, s, t, img: max(candidates(img), key=lambda x: miou(confusion(s, t, x))),
    "each frame's best (ceiling)": lambda sc, s, t, img: best_threshold(s, t),
}

shares = {}
for w in range(5):
    for sc, s, t, img in frames(w, RUNS[0][1]):
        shares.setdefault(sc, []).append(t.mean())
SCENE_SHARE.update({k: float(np.mean(v)) for k, v in shares.items()})
loaded = {run: list(frames(*run)) for run in RUNS}
for name, rule in RULES.items():
    per_run, per_scene = [], {}
    for run in RUNS:
        total = np.zeros(4)
        for sc, s, t, img in loaded[run]:
            c = confusion(s, t, rule(sc, s, t, img))
            total += c
            per_scene[sc] = per_scene.get(sc, 0) + c
        per_run.append(miou(total))
    print(f"{name:40s} {np.mean(per_run):.4f}  " + " ".join(f"{k} {miou(v):.3f}" for k, v in sorted(per_scene.items())))
# One threshold per scene and run, chosen with the scene's test truth.
grid = np.linspace(0.01, 0.99, 99)
per_run = []
for run in RUNS:
    total = np.zeros(4)
    for sc in {f[0] for f in loaded[run]}:
        these = [f for f in loaded[run] if f[0] == sc]
        total += max((sum(confusion(s, t, x) for _, s, t, _ in these) for x in grid), key=miou)
    per_run.append(miou(total))
print(f"{'one threshold per scene (truth)':40s} {np.mean(per_run):.4f}")
