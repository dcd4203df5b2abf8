"""scikit-image's SLIC on every PNG in a folder, for `cargo xtask slic-reference`.

Usage: python3 slic_reference.py <folder> <segments> <compactness> <iterations> <min_size_factor>
Writes <name>.skimage.u32 (one little-endian uint32 label per pixel, row-major) beside
each <name>.png and prints scikit-image's version and the median milliseconds per image. Needs scikit-image.
"""

import pathlib
import sys
import time

import numpy as np
import skimage
from skimage.io import imread
from skimage.segmentation import slic


def main():
    folder = pathlib.Path(sys.argv[1])
    segments, compactness, iterations, min_size = int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5])
    times = []
    for path in sorted(folder.glob("*.png")):
        image = imread(path)[..., :3]
        start = time.perf_counter()
        labels = slic(
            image,
            n_segments=segments,
            compactness=compactness,
            max_num_iter=iterations,
            sigma=0,
            convert2lab=True,
            enforce_connectivity=True,
            min_size_factor=min_size,
            start_label=0,
        )
        times.append(time.perf_counter() - start)
        labels.astype("<u4").tofile(path.with_suffix(".skimage.u32"))
    times.sort()
    print(skimage.__version__, f"{1e3 * times[len(times) // 2]:.2f}")


if __name__ == "__main__":
    main()
