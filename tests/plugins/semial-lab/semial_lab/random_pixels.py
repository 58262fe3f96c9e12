"""A labelling strategy of one's own: the human labels pixels drawn at random (as many as
``semi`` draws by region impurity), pseudo labels as ``semi``."""

from __future__ import annotations

import numpy as np

from semial.labelling.selection import scaled_alpha
from semial.labelling.strategies import Semi
from semial.metrics import IGNORE_INDEX


class RandomPixels(Semi):
    name = "random_pixels"
    description = "sparse human labels at random pixels, plus sparse pseudo labels"

    def label_frame(self, frame, num_classes, rng):
        alpha = scaled_alpha(self.config.human_alpha, frame.labels.size)
        truth = frame.labels.ravel()
        labelled = np.flatnonzero(truth != IGNORE_INDEX)
        pick = rng.choice(labelled, size=min(alpha, labelled.size), replace=False)
        out = np.full(truth.size, IGNORE_INDEX, np.uint8)
        out[pick] = truth[pick]
        return out.reshape(frame.labels.shape)
