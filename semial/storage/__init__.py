"""What a run keeps on disk below the loop: the frames each mission captured
(:mod:`~semial.storage.frames`), its ``.npz`` arrays (:mod:`~semial.storage.arrays`) and the
replay buffers of a deployment sequence (:mod:`~semial.storage.buffers`).

The run folder itself (config, metrics, state) is :mod:`semial.campaign.run_folder`: it
holds the campaign's config, so it sits with the loop, above the labelling that reads the
frames stored here."""
