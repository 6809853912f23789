"""A step's set-up runs on one BLAS thread (viscobeam_ros/sim/blas.py), and the caller's
BLAS thread counts are what they were afterwards."""

import threadpoolctl

from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim import exponential, integrators


def _blas_threads() -> list[int]:
    return [info["num_threads"] for info in threadpoolctl.threadpool_info()
            if info["user_api"] == "blas"]


def test_the_step_matrices_are_built_on_one_blas_thread(monkeypatch):
    seen = []
    original = exponential.expm

    def watched(matrix):
        seen.append(_blas_threads())
        return original(matrix)

    monkeypatch.setattr(exponential, "expm", watched)
    with threadpoolctl.threadpool_limits(2, user_api="blas"):
        before = _blas_threads()
        assert before and max(before) == 2          # a BLAS that could use both cores
        stepper = integrators.make_stepper(ArmSystem(ArmParameters(), "torque"), 1e-3)
        assert type(stepper).__name__ == "ExponentialIntegrator" and seen
        assert all(counts == [1] * len(before) for counts in seen)
        assert _blas_threads() == before
