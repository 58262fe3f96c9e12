"""Who labels what after each mission: the strategies (:mod:`~semial.labelling.strategies`,
``full``, ``semi``, ``self``, ``clicks``), the sparse label selection they draw with
(:mod:`~semial.labelling.selection`: region impurity for the human, low map uncertainty for
pseudo labels), the simulated annotator of map segments (:mod:`~semial.labelling.clicks`),
the training set a re-training gets (:mod:`~semial.labelling.training_set`), the held-out
validation images (:mod:`~semial.labelling.validation`) and their settings
(:mod:`~semial.labelling.config`)."""
