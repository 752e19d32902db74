"""Learning the descriptor models on datasets (the ``training`` stage; ``oreos train``).

In the order the data flows:

* :mod:`~oreos.training.cache`: uint16 range-image caches of datasets;
* :mod:`~oreos.training.data`: worlds (dataset folders, KITTI roots, bags) to cached sequences;
* :mod:`~oreos.training.val_split`: a validation split of the training data (no ``--val``);
* :mod:`~oreos.training.run_files`: the run's files read back (YAML config, ``checkpoint.json``), checked;
* :mod:`~oreos.training.config`: :class:`~oreos.training.config.TrainConfig`, its bounds, YAML + CLI overrides;
* :mod:`~oreos.training.sampling`: triplet sampling (similar, random and hard negatives), yaw targets, rolls;
* :mod:`~oreos.training.augment`: image-space damage of anchors;
* :mod:`~oreos.training.losses`: triplet, contrastive and aligned place losses;
* :mod:`~oreos.training.batches`: the pool of training scans, triplet batches, descriptors of image stacks;
* :mod:`~oreos.training.validation`: recall@1 and yaw error on held-out sequences each epoch;
* :mod:`~oreos.training.checkpoint`: model + optimizer checkpoints (safetensors + JSON, no pickle);
* :mod:`~oreos.training.curves`: ``log.csv`` and ``curves.png``;
* :mod:`~oreos.training.trainer`: :class:`~oreos.training.trainer.Trainer`, the resumable loop.
"""
