"""Models: range image -> descriptors, the learned heart of the data flow.

Every architecture is a :class:`~oreos.models.base.DescriptorModel` giving a place descriptor ``v``
(for kNN retrieval) and an orientation descriptor ``w`` (for yaw): the faithful OREOS
(:mod:`~oreos.models.oreos`, with the paper's yaw network :mod:`~oreos.models.yaw`), the
yaw-equivariant ``oreos-eq`` (:mod:`~oreos.models.oreos_eq`, the default) and LocNet
(:mod:`~oreos.models.locnet`). :mod:`~oreos.models.registry` builds one by name,
:mod:`~oreos.models.weights` reads and writes safetensors with their JSON,
:mod:`~oreos.models.loading` picks the model to localize with, :mod:`~oreos.models.gaps` fills a
range image's missing rings. A new architecture is a module here and an entry in the registry; its
shipped weights go in :mod:`oreos.weights`.
"""
