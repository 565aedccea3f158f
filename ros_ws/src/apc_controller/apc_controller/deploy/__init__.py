"""Deployment without torch: a bundle's controller as one ONNX graph, and the onnxruntime controller.

- :mod:`~apc_controller.deploy.onnx_policy` (numpy + onnxruntime, no torch): the file contract of the
  export and :class:`~apc_controller.deploy.onnx_policy.OnnxPolicy`, which steps like a
  :class:`~apc_controller.learning.bundle.PolicyBundle`.
- :mod:`~apc_controller.deploy.onnx_export` (torch, onnx): writes the export next to the bundle
  (``scripts/export_onnx.py``).
"""
