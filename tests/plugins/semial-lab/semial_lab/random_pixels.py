"""A labelling strategy of one's own: the human labels pixels drawn at random (as many as
``semi`` draws by region impurity), pseudo labels as ``semi``."""

from __future__ import annotations

from semial.labelling.strategies import Semi


class RandomPixels(Semi):
    name = "random_pixels"
    description = "sparse human labels at random pixels, plus sparse pseudo labels"

    def pixel_scores(self, frame, num_classes, rng):
        return rng.random(frame.labels.shape)  # every pixel as worth a label as any other
