"""Models: range image -> descriptors, the learned heart of the data flow.

Every architecture is a :class:`~oreos.models.base.DescriptorModel` giving a place descriptor ``v``
(for kNN retrieval) and an orientation descriptor ``w`` (for yaw): the faithful OREOS
(:mod:`~oreos.models.oreos`, with the paper's yaw network :mod:`~oreos.models.yaw`), the
yaw-equivariant ``oreos-eq`` (:mod:`~oreos.models.oreos_eq`, the default) and LocNet
(:mod:`~oreos.models.locnet`). :mod:`~oreos.models.registry` builds one by name,
:mod:`~oreos.models.weights` reads and writes safetensors with their JSON,
:mod:`~oreos.models.loading` picks the model to localize with, :mod:`~oreos.models.gaps` fills a
range image's missing rings; :mod:`~oreos.models.config` holds :class:`~oreos.models.config.ModelConfig`.
A new architecture is a module here and an entry in the registry; its shipped weights go in
:mod:`oreos.weights`.

Inference without torch (the default ``oreos localize`` and ``oreos serve`` path):
:mod:`~oreos.models.onnx_runtime` runs a shipped model's ONNX export in ONNX Runtime (checked
against the weights it was exported from, :mod:`~oreos.models.onnx_export` and
``scripts/export_onnx.py`` make it), :mod:`~oreos.models.numpy_ops` has the non-learned maths in
numpy, and :mod:`~oreos.models.inference` is the one numpy interface over both runtimes. The
torch modules (the architectures, the registry) are imported only where a torch model runs.
"""
