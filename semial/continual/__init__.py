"""Continual learning over a sequence of deployments to different worlds: the sequence
runner (:mod:`~semial.continual.sequence`), the memories that choose what is replayed
(:mod:`~semial.continual.memory`), the transfer measures (:mod:`~semial.continual.transfer`)
and their report (:mod:`~semial.continual.sequence_report`)."""
