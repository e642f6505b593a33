"""Export trained policies to ONNX (needs torch and onnx: ``pip install robotkit[train]``).

    from robotkit.export import export_run

    result = export_run("runs/pendulum-r-td3-s0", "pendulum.onnx")
    print(result.parity.describe())   # onnxruntime vs torch over one twin episode

:mod:`robotkit.runtime` runs the file without torch.
"""

from __future__ import annotations

from robotkit.export.onnx_export import (
    OPSET,
    PARITY_TOLERANCE,
    QUANTIZATIONS,
    ActionError,
    ExportError,
    ExportResult,
    export_policy,
    export_run,
    policy_graph,
    policy_metadata,
    quantize_int8,
)

__all__ = [
    "OPSET",
    "PARITY_TOLERANCE",
    "QUANTIZATIONS",
    "ActionError",
    "ExportError",
    "ExportResult",
    "export_policy",
    "export_run",
    "policy_graph",
    "policy_metadata",
    "quantize_int8",
]
