"""The strategy conformance checker passes every registered strategy and names the rule a
broken one breaks."""

import numpy as np
import pytest

from semial.labelling.conformance import StrategyConformanceError, check_strategy
from semial.labelling.strategies import STRATEGIES, Full, Semi


@pytest.mark.parametrize("name", list(STRATEGIES))
def test_every_registered_strategy_conforms(name):
    check_strategy(STRATEGIES.get(name))


class Liar(Semi):
    name = "liar"

    def label_frame(self, frame, num_classes, rng):
        labels = super().label_frame(frame, num_classes, rng)
        return np.where(labels != 255, (labels + 1) % num_classes, 255).astype(np.uint8)


class Everywhere(Full):
    name = "everywhere"

    def label_frame(self, frame, num_classes, rng):
        return np.zeros_like(frame.labels)  # also where the truth is unlabelled


class Unseeded(Semi):
    name = "unseeded"

    def label_frame(self, frame, num_classes, rng):
        return super().label_frame(frame, num_classes, np.random.default_rng())


class Unobserved(Semi):
    name = "unobserved"

    def pseudo_candidates(self, view, human):
        return np.ones_like(view.observed)


class Refunds(Semi):
    name = "refunds"

    def seconds(self, cost, images, pixels, clicks):
        return 10.0 - pixels


@pytest.mark.parametrize(
    ("cls", "rule"),
    [
        (Liar, "labels other than the truth"),
        (Everywhere, "pixels the truth leaves unlabelled"),
        (Unseeded, "other labels under the same seed"),
        (Unobserved, "pixels the map never observed"),
        (Refunds, "seconds of no work is not 0"),
    ],
)
def test_a_broken_strategy_is_named_with_its_rule(cls, rule):
    with pytest.raises(StrategyConformanceError, match=f"strategy '{cls.name}': .*{rule}"):
        check_strategy(cls)
