"""The step-size controller against error models whose answer is known in closed form."""

import pytest

from hatching_fenicsx import parameters as P
from hatching_fenicsx.schemes import stepping as S


def drive(controller, error_of, t_end, max_attempts=10_000):
    """Advance a model problem with local error ``error_of(t, dt)``; (accepted errors, rejections)."""
    t, errors = 0.0, []
    for _ in range(max_attempts):
        if t >= t_end:
            break
        dt = controller.step_to(t, [t_end])
        error = error_of(t, dt)
        if error > 1.0:
            assert controller.reject("error estimate", error)
            continue
        controller.accept(error, newton_iterations=3)
        t += dt
        errors.append(error)
    return errors, controller.rejected


@pytest.mark.parametrize("gain", [0.3, 0.7])
def test_constant_error_coefficient_settles_on_the_pi_fixed_point(gain):
    """err = C dt^k with constant C: at the fixed point SAFETY err^(-K_I/k) = 1, i.e. err = SAFETY^(k/K_I)
    (0.50 of the tolerance with the default integral gain 0.3, 0.74 with 0.7)."""
    controller = S.StepController(P.Numerics(dt_initial=0.01, dt_max=1e3, step_integral_gain=gain))
    errors, rejected = drive(controller, lambda t, dt: 50.0 * dt ** S.ERROR_ORDER, t_end=200.0)
    assert rejected == 0
    assert errors[len(errors) // 2] == pytest.approx(S.SAFETY ** (S.ERROR_ORDER / gain), rel=1e-3)


def test_a_growing_error_coefficient_is_followed_without_rejections():
    """C(t) rising a hundredfold along the run (a stiffening problem): the proportional part anticipates it."""
    controller = S.StepController(P.Numerics(dt_initial=0.01, dt_max=1e3))
    errors, rejected = drive(controller, lambda t, dt: (1 + t) ** 2 * dt ** S.ERROR_ORDER, t_end=100.0)
    # the smallest error after the start-up and before the landing on t_end
    assert rejected == 0 and max(errors) <= 1.0 and min(errors[10:-2]) > 0.3


def test_rejections_are_counted_by_reason_and_the_memory_survives_a_checkpoint():
    controller = S.StepController(P.Numerics())
    controller.accept(0.5, 3)
    controller.reject("error estimate", 2.0)
    controller.reject("DIVERGED_MAX_IT")
    restored = S.StepController(P.Numerics())
    restored.restore(controller.state())
    assert restored.rejections == {"error estimate": 1, "DIVERGED_MAX_IT": 1} and restored.rejected == 2
    controller.accept(0.6, 3)
    restored.accept(0.6, 3)
    assert restored.dt == controller.dt
