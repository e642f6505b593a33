"""Run exported policies without PyTorch: onnxruntime and numpy only.

    from robotkit.runtime import OnnxPolicy

    policy = OnnxPolicy("pendulum.onnx", robot="pendulum")
    policy.reset()                      # at every episode start
    action = policy.act(observation)    # float32 (action_dim,), or an int if discrete

This package never imports torch (a test runs it where importing torch fails).
"""

from __future__ import annotations

from robotkit.runtime.policy import (
    DIGEST_KEY,
    FORMAT_KEY,
    FORMAT_VERSION,
    REQUIRED_KEYS,
    ObservationError,
    OnnxPolicy,
    PolicyFileError,
    PolicyInfo,
    RobotMismatchError,
    open_session,
    read_info,
    session_options,
)
from robotkit.runtime.shipped import ShippedPolicy, ShippedPolicyError, load_shipped, shipped_names

__all__ = [
    "DIGEST_KEY",
    "FORMAT_KEY",
    "FORMAT_VERSION",
    "REQUIRED_KEYS",
    "ObservationError",
    "OnnxPolicy",
    "PolicyFileError",
    "PolicyInfo",
    "RobotMismatchError",
    "ShippedPolicy",
    "ShippedPolicyError",
    "load_shipped",
    "open_session",
    "read_info",
    "session_options",
    "shipped_names",
]
