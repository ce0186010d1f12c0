"""The benchmark's methods, one family per module, each a registered BenchmarkMethod (see `base`).

Importing this package (or any module in it) registers the built-in ones first, in BUILT_IN order:
the registry's order is the tables' order, so it is spelled out here rather than left to the order
of import statements (which a formatter sorts)."""

from importlib import import_module

from dfgat.eval.methods.base import (
    METHOD_CLASSES,
    METHODS,
    BenchmarkMethod,
    BenchmarkSettings,
    KeypointSource,
    MethodInputs,
    PairContext,
    needs_weights,
    register_method,
)

BUILT_IN = ("icp_identity", "fpfh_ransac", "kiss_matcher", "keypoints_ransac", "dense", "learned_matcher")
for _module in BUILT_IN:
    import_module(f"{__name__}.{_module}")

__all__ = [
    "BUILT_IN",
    "METHOD_CLASSES",
    "METHODS",
    "BenchmarkMethod",
    "BenchmarkSettings",
    "KeypointSource",
    "MethodInputs",
    "PairContext",
    "needs_weights",
    "register_method",
]
