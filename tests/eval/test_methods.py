"""The benchmark's extension point: a method is one registered class, evaluated like the built-in ones."""

import numpy as np
import pytest

from dfgat.eval.benchmark import MATCHER_METHODS, METHODS, RegistrationBenchmark, summarise
from dfgat.eval.methods import METHOD_CLASSES, BenchmarkMethod, PairContext, needs_weights, register_method
from dfgat.eval.records import PairRecord
from dfgat.geometry.se3 import make_transform, rotation_about_axes
from dfgat.pipelines.poses import RegistrationResult

BUILT_IN_METHODS = [
    "icp_identity",
    "fpfh_ransac",
    "fpfh_ransac_icp",
    "kiss_matcher",
    "keypoints_ransac",
    "dense_ransac",
    "dense_robin",
    "mdgat",
    "dfgat",
    "dfgat_icp",
]


@pytest.fixture
def registry():
    """The registry, put back as it was after the test (a toy method must not leak into others)."""
    before = dict(METHOD_CLASSES)
    yield METHOD_CLASSES
    METHOD_CLASSES.clear()
    METHOD_CLASSES.update(before)


def test_the_built_in_methods_keep_their_names_and_order():
    assert list(METHODS) == BUILT_IN_METHODS
    assert METHODS["fpfh_ransac_icp"] == "FPFH + RANSAC + ICP" and METHODS["dfgat"] == "DFGAT"
    assert MATCHER_METHODS == ("mdgat", "dfgat", "dfgat_icp")
    assert needs_weights(["icp_identity", "fpfh_ransac"]) is False
    assert needs_weights(["fpfh_ransac", "keypoints_ransac"]) is True


def test_a_registered_method_is_evaluated_by_the_benchmark(registry):
    seen: list[PairContext] = []

    @register_method
    class Identity(BenchmarkMethod):
        labels = {"toy_identity": "Identity (toy)"}

        def run(self, pair: PairContext) -> list[PairRecord]:
            seen.append(pair)
            return [pair.record("toy_identity", RegistrationResult(np.eye(4), 0.0, 0.0, 0, {"toy": 0.5}))]

    assert list(METHODS) == [*BUILT_IN_METHODS, "toy_identity"]  # after the built-in ones
    assert METHODS["toy_identity"] == "Identity (toy)" and not needs_weights(["toy_identity"])
    rng = np.random.default_rng(0)
    src = rng.uniform(-20, 20, (500, 3)).astype(np.float32)
    truth = make_transform(rotation_about_axes(0.0, 0.0, np.radians(3.0)), np.array([1.0, 0.5, 0.0]))
    benchmark = RegistrationBenchmark(["toy_identity", "icp_identity"])  # no weights needed
    records = benchmark.evaluate_pair(src, src, truth, 8, 11, 0)
    # the tables' (registry's) order, not the order asked for
    assert [r.method for r in records] == ["icp_identity", "toy_identity"]
    toy = records[1]
    assert (toy.sequence, toy.src_frame, toy.ref_frame) == (8, 11, 0)
    assert toy.rte_cm == pytest.approx(100 * np.hypot(1.0, 0.5)) and toy.rre_deg == pytest.approx(3.0)
    assert toy.success and toy.time_s == 0.5 and np.isnan(toy.precision)
    (pair,) = seen
    assert pair.src_entry is None and pair.repeatability == {}  # no keypoint method: no backbone run
    assert summarise(records)["toy_identity"]["label"] == "Identity (toy)"

    with pytest.raises(ValueError, match=r"methods \['toy_identity'\] are registered already"):

        @register_method
        class Again(Identity):
            pass


def test_a_method_that_needs_what_the_benchmark_lacks_is_refused_by_name(registry):
    @register_method
    class ToyKeypoints(BenchmarkMethod):
        labels = {"toy_keypoints": "Toy keypoints"}
        needs_keypoints = True

        def run(self, pair: PairContext) -> list[PairRecord]:
            raise AssertionError("never run")

    assert needs_weights(["toy_keypoints"])
    with pytest.raises(
        ValueError, match=r"methods \['toy_keypoints'\] cannot run: needs the backbone's keypoints"
    ):
        RegistrationBenchmark(["toy_keypoints"])
    with pytest.raises(
        ValueError,
        match=r"methods \['keypoints_ransac'\] cannot run: needs the backbone's keypoints .*; "
        r"methods \['dfgat_icp'\] cannot run: needs DFGAT weights",
    ):
        RegistrationBenchmark(["keypoints_ransac", "dfgat_icp"])
    with pytest.raises(ValueError, match=r"unknown methods \['sift'\]"):
        RegistrationBenchmark(["sift"])


def test_a_users_method_module_is_imported_by_name(registry, tmp_path, monkeypatch):
    """dfgat-eval method_modules=[my_methods] methods=[my_identity]: the user's file registers it."""
    from dfgat.eval.runner import import_method_modules

    (tmp_path / "my_methods.py").write_text(
        "import numpy as np\n"
        "from dfgat.eval.methods import BenchmarkMethod, register_method\n"
        "from dfgat.pipelines.poses import RegistrationResult\n\n"
        "@register_method\n"
        "class MyIdentity(BenchmarkMethod):\n"
        "    labels = {'my_identity': 'Mine'}\n\n"
        "    def run(self, pair):\n"
        "        return [pair.record('my_identity', RegistrationResult(np.eye(4), 0.0, 0.0, 0))]\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    import_method_modules(["my_methods"])
    assert METHODS["my_identity"] == "Mine"
    with pytest.raises(ValueError, match="method_modules: cannot import 'no_such_methods'"):
        import_method_modules(["no_such_methods"])
    monkeypatch.delitem(__import__("sys").modules, "my_methods")
