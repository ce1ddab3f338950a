"""The co-simulation master: step order, validation before the run, errors, externals, recording."""

from __future__ import annotations

import numpy as np
import pytest

from cosim_components import Failing, Gain, Integrator
from fmu.errors import UserError
from fmu.cosim.master import Connection, Master, Recorder, SimulationError, Stepper
from fmu.cosim.plan import Plan

LOOP = ["plant.x -> controller.x", "controller.y -> plant.u"]


def closed_loop(feedthrough: bool, **kwargs) -> Master:
    return Master([Integrator(), Gain(feedthrough=feedthrough)], LOOP, **kwargs)


def test_feedthrough_controller_sees_the_state_of_the_same_point():
    master = closed_loop(feedthrough=True)
    master.initialize(start_values={"plant": {"x": 1.0}})
    rec = master.run(steps=4)
    assert rec.status == "completed"
    np.testing.assert_allclose(rec["time"], [0, 1, 2, 3, 4])
    np.testing.assert_allclose(rec["plant.x"], [1, 0.5, 0.25, 0.125, 0.0625])  # x+ = x - 0.5 x
    np.testing.assert_allclose(rec["controller.y"], -0.5 * rec["plant.x"])


def test_delayed_controller_acts_on_the_previous_state():
    master = closed_loop(feedthrough=False)
    master.initialize(start_values={"plant": {"x": 1.0}})
    rec = master.run(steps=4)
    x, y = [1.0], [0.0]  # y_k = -0.5 x_{k-1}, y_0 = 0
    for _ in range(4):
        x.append(x[-1] + y[-1])
        y.append(-0.5 * x[-2])
    np.testing.assert_allclose(rec["plant.x"], x)
    np.testing.assert_allclose(rec["controller.y"], y)


def test_order_is_independent_of_the_component_list_order():
    master = Master([Gain(), Integrator()], LOOP)
    master.initialize(start_values={"plant": {"x": 1.0}})
    np.testing.assert_allclose(master.run(steps=2)["plant.x"], [1, 0.5, 0.25])


def test_algebraic_loop_is_refused_naming_the_cycle():
    with pytest.raises(UserError, match=r"algebraic loop.*a\.y -> b\.x -> b\.y -> a\.x -> a\.y|algebraic loop.*b\.y -> a\.x -> a\.y -> b\.x -> b\.y"):
        Master([Gain("a"), Gain("b")], ["a.y -> b.x", "b.y -> a.x"])


def test_loop_through_a_delayed_component_is_accepted():
    Master([Gain("a"), Gain("b", feedthrough=False)], ["a.y -> b.x", "b.y -> a.x"])


@pytest.mark.parametrize(
    ("connections", "externals", "message"),
    [
        (["ghost.x -> controller.x"], (), r"unknown component 'ghost'"),
        (["plant.z -> controller.x"], (), r"component 'plant' has no variable 'z'"),
        (["plant.x -> controller.y"], (), r"controller\.y is an output; a connection ends at an input"),
        (["plant.u -> controller.x"], (), r"plant\.u is an input; a connection starts at an output"),
        (["plant.gain -> controller.x"], (), r"plant\.gain is a parameter"),
        (["plant.x -> controller.x", "controller.y -> plant.u"], ["plant.u"], r"plant\.u is driven twice"),
        (["plant.x -> controller.x", "plant.x -> controller.x"], (), r"controller\.x is driven twice"),
        (["plant.x -> controller.x"], ["plant.x"], r"plant\.x is an output, not an input"),
    ],
)
def test_bad_systems_are_refused_before_the_run(connections, externals, message):
    with pytest.raises(UserError, match=message):
        Master([Integrator(), Gain()], connections, external_inputs=externals, source="loop.ssd")


def test_error_messages_name_the_source_and_element():
    bad = Connection("plant", "z", "controller", "x", where="ssd:Connection #1")
    with pytest.raises(UserError, match=r"^loop\.ssd: ssd:Connection #1: component 'plant' has no variable 'z'$"):
        Master([Integrator(), Gain()], [bad], source="loop.ssd")


def test_type_mismatch_is_refused():
    with pytest.raises(UserError, match=r"type mismatch: plant\.x is Real, controller\.x is Integer"):
        Master([Integrator(), Gain(type="Integer")], ["plant.x -> controller.x"])


def test_required_input_left_unconnected_is_refused():
    with pytest.raises(UserError, match=r"input plant\.u: required input is neither connected nor external"):
        Master([Integrator(required=True)], [])
    Master([Integrator(required=True)], [], external_inputs=["plant.u"])  # external is fine


def test_unknown_parameter_is_refused():
    master = Master([Integrator()], [])
    with pytest.raises(UserError, match=r"component 'plant' has no variable 'gian'"):
        master.initialize(parameters={"plant": {"gian": 2.0}})


def test_external_inputs_drive_the_plant_from_the_current_point():
    master = Master([Integrator()], [], external_inputs=["plant.u"])
    u = master.external_handle("plant.u")
    x = master.output_handle("plant.x")
    master.initialize(start_values={"plant": {"x": 1.0}})
    for value in (2.0, -1.0, 0.5):
        master.set_external(u, value)
        master.step()
    assert master.output(x)[0] == pytest.approx(1 + 2 - 1 + 0.5)
    rec = master.recording
    np.testing.assert_allclose(rec["plant.u"], [2.0, -1.0, 0.5, 0.5])  # action applied from that row's time
    np.testing.assert_allclose(rec["plant.x"], [1.0, 3.0, 2.0, 2.5])


def test_an_external_feeding_a_feedthrough_component_is_re_evaluated_before_the_step():
    master = Master([Gain(), Integrator()], ["controller.y -> plant.u"], external_inputs=["controller.x"])
    handle = master.external_handle("controller.x")
    master.initialize()
    master.set_external(handle, 4.0)
    master.step()
    assert master.signal("plant.x") == pytest.approx(-2.0)
    assert master.recording["controller.y"][0] == pytest.approx(-2.0)


def test_one_external_can_drive_several_inputs():
    master = Master([Integrator("a"), Integrator("b")], [], external_inputs={"thrust": ["a.u", "b.u"]})
    master.initialize()
    master.set_external(master.external_handle("thrust"), 1.5)
    master.step()
    assert master.signal("a.x") == master.signal("b.x") == pytest.approx(1.5)


def test_model_error_stops_the_run_and_keeps_the_recording():
    master = Master([Failing(fail_at=3.0), Gain()], LOOP)
    master.initialize(start_values={"plant": {"x": 1.0}})
    with pytest.raises(SimulationError) as info:
        master.run(steps=10)
    err = info.value
    assert (err.component, err.time) == ("plant", 3.0)
    assert "blew up" in str(err) and "t=3" in str(err)
    assert err.recording.status == "error"
    np.testing.assert_allclose(err.recording["time"], [0, 1, 2, 3])
    np.testing.assert_allclose(err.recording["plant.x"], [1, 0.5, 0.25, 0.125])
    with pytest.raises(RuntimeError):
        master.step()


def test_stop_on_records_the_stopping_row():
    master = Master([Integrator()], [], external_inputs=["plant.u"], record=["plant.x"])
    master.initialize()
    master.set_external(master.external_handle("plant.u"), 1.0)
    rec = master.run(steps=10, stop_on=["plant.x"])
    assert rec.status == "stopped" and "plant.x at t=1" in rec.reason
    np.testing.assert_allclose(rec["plant.x"], [0.0, 1.0])


def test_reset_and_reinitialize_start_over():
    master = closed_loop(feedthrough=True)
    master.initialize(start_values={"plant": {"x": 1.0}})
    first = master.run(steps=3)["plant.x"]
    master.reset()
    np.testing.assert_allclose(master.run(steps=3)["plant.x"], first)
    master.initialize(start_values={"plant": {"x": 2.0}})
    np.testing.assert_allclose(master.run(steps=3)["plant.x"], 2 * first)


def test_recording_grows_beyond_its_first_allocation():
    master = Master([Integrator()], [], external_inputs=["plant.u"])
    master.initialize()
    master.set_external(master.external_handle("plant.u"), 1.0)
    for _ in range(300):
        master.step()
    rec = master.recording
    assert len(rec) == 301
    np.testing.assert_allclose(rec["plant.x"], np.arange(301.0))


def test_no_recording_when_asked_and_parameters_reach_the_component():
    master = Master([Integrator()], [], external_inputs=["plant.u"], record=False, parameters={"plant": {"gain": 3.0}})
    master.initialize(start_values={"plant": {"u": 1.0}})
    master.step()
    assert master.signal("plant.x") == pytest.approx(3.0)
    assert len(master.recording) == 0


class Spy(Gain):
    """A gain that logs every call the stepper could make."""

    def __init__(self, name: str, **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.calls: list[str] = []

    def setup(self, start_time, parameters, start_values):
        self.calls.append("setup")
        super().setup(start_time, parameters, start_values)

    def set_inputs(self, values):
        self.calls.append("set")
        super().set_inputs(values)

    def do_step(self, time, step_size):
        self.calls.append("step")
        super().do_step(time, step_size)


def test_the_plan_refuses_an_algebraic_loop_before_anything_is_set_up():
    a, b, plant = Spy("a"), Spy("b"), Integrator()
    with pytest.raises(UserError, match=r"^loop\.ssd: algebraic loop \(direct feedthrough cycle\)"):
        Plan([plant, a, b], ["a.y -> b.x", "b.y -> a.x", "b.y -> plant.u"], source="loop.ssd")
    with pytest.raises(UserError, match=r"algebraic loop"):
        Master([plant, a, b], ["a.y -> b.x", "b.y -> a.x", "b.y -> plant.u"])
    assert a.calls == b.calls == plant.calls == []


def test_the_plan_refuses_an_algebraic_loop_without_instantiating_the_fmu(vessel_fmu):
    from fmu.fmi.fmu_component import FMUComponent

    vessel = FMUComponent(vessel_fmu, name="vessel")
    with pytest.raises(UserError, match=r"algebraic loop.*a\.y"):
        Plan([vessel, Spy("a"), Spy("b")], ["a.y -> b.x", "b.y -> a.x", "b.y -> vessel.tau_u"],
             external_inputs=["vessel.tau_r"])
    assert vessel.instance is None


def test_a_plan_orders_and_names_without_running():
    plant, controller = Integrator(), Spy("controller")
    plan = Plan([controller, plant], LOOP, step_size=0.5)
    names = [(plan.components[ci].name, "in" if kind == 0 else "out") for ci, kind in plan.order]
    assert names.index(("plant", "out")) < names.index(("controller", "in")) < names.index(("controller", "out")) < names.index(("plant", "in"))
    assert plan.output_handle("controller.x").names == ("plant.x",)  # an input reads the signal driving it
    assert plan.step_size == 0.5 and plant.calls == controller.calls == []


def test_a_stepper_runs_a_plan_into_a_recorder():
    plan = Plan([Integrator(), Gain()], LOOP)
    slots = plan.record_slots(["plant.x"])
    stepper = Stepper(plan, Recorder(slots, [plan.slot_names[s] for s in slots], plan.step_size))
    stepper.initialize(start_values={"plant": {"x": 1.0}})
    rec = stepper.run(steps=2)
    assert list(rec.columns) == ["time", "plant.x", "controller.y"] and rec.status == "completed"
    np.testing.assert_allclose(rec["plant.x"], [1, 0.5, 0.25])
    stepper.close()
    assert len(Stepper(plan).run(steps=3)) == 0  # no recorder: nothing recorded


def test_the_step_hook_stops_the_run_and_its_row_is_recorded():
    master = Master([Integrator()], [], external_inputs=["plant.u"], record=["plant.x"])
    master.initialize()
    u = master.external_handle("plant.u")
    x = master.output_handle("plant.x")
    master.set_external(u, 1.0)
    seen: list[int] = []

    def on_step(stepper: Stepper) -> str | None:
        seen.append(stepper.steps_done)
        stepper.set_external(u, 2.0)  # applies from this point on
        return f"x reached {stepper.output(x)[0]:g}" if stepper.output(x)[0] >= 5.0 else None

    rec = master.run(steps=10, on_step=on_step)
    assert rec.status == "stopped" and rec.reason == "x reached 5"
    assert seen == [1, 2, 3]
    np.testing.assert_allclose(rec["time"], [0, 1, 2, 3])
    np.testing.assert_allclose(rec["plant.x"], [0, 1, 3, 5])
    np.testing.assert_allclose(rec["plant.u"], [1, 2, 2, 2])
    assert master.run(steps=2, on_step=lambda s: False).status == "completed"  # a falsy result goes on


def test_a_step_hook_returning_true_stops_without_a_reason():
    master = Master([Integrator()], [], external_inputs=["plant.u"])
    rec = master.run(steps=5, on_step=lambda stepper: stepper.time >= 2)
    assert (rec.status, rec.reason, len(rec)) == ("stopped", "", 3)


def test_skips_setting_inputs_that_cannot_have_changed():
    plant = Integrator()
    master = Master([plant], [], external_inputs=["plant.u"], record=False)
    master.initialize()
    plant.calls.clear()
    master.step()
    assert plant.calls == ["set", "step", "get"]


# -- with the vessel FMU ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def vessel_fmu():
    from fmu.fmi.models import build_vessel_fmu

    return build_vessel_fmu()


def vessel_master(path, **kwargs) -> Master:
    from fmu.fmi.fmu_component import FMUComponent

    return Master([FMUComponent(path, name="vessel")], [], external_inputs=["vessel.tau_u", "vessel.tau_r"], **kwargs)


def test_recording_matches_a_hand_loop_over_the_fmu(vessel_fmu):
    from fmu.fmi.runtime import FMUInstance

    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(20, 2))
    start = {"X": 9.0, "Y": 5.0, "psi": 4.71238898038469}
    master = vessel_master(vessel_fmu)
    master.initialize(start_values={"vessel": start})
    handle = master.external_handle(["vessel.tau_u", "vessel.tau_r"])
    for a in actions:
        master.set_external(handle, a)
        master.step()
    rec = master.recording

    inst = FMUInstance(vessel_fmu, "hand", inputs=["tau_u", "tau_r"], outputs=["u", "v", "r", "X", "Y", "psi"])
    inst.setup(0.0, {}, start)
    rows = [inst.get_outputs().copy()]
    for k, a in enumerate(actions):
        inst.set_inputs(a)
        inst.do_step(float(k), 1.0)
        rows.append(inst.get_outputs().copy())
    inst.free()
    expected = np.array(rows)
    for j, name in enumerate(["u", "v", "r", "X", "Y", "psi"]):
        np.testing.assert_array_equal(rec[f"vessel.{name}"], expected[:, j])
    np.testing.assert_array_equal(rec["vessel.tau_u"][:-1], actions[:, 0])
    assert rec["vessel.u"][1] == pytest.approx(1 / 19 * actions[0, 0])  # from rest u_1 = tau_u / m11 (eq. (5), README "The model and the task")
    master.close()


def test_fmu_error_stops_the_run_with_component_time_and_the_recording(vessel_fmu):
    master = vessel_master(vessel_fmu)
    master.initialize()
    handle = master.external_handle(["vessel.tau_u", "vessel.tau_r"])
    for value in (1.0, 1.0, 1.0, float("nan")):
        master.signals[handle.index] = [value, 0.0]  # past set_external, which refuses NaN: the FMU's own check
        if np.isnan(value):
            with pytest.raises(SimulationError) as info:
                master.step()
        else:
            master.step()
    err = info.value
    assert err.component == "vessel" and err.time == 3.0 and "not finite" in err.message
    np.testing.assert_allclose(err.recording["time"], [0, 1, 2, 3])
    assert err.recording["vessel.u"][1] == pytest.approx(1 / 19)
    master.close()


class FirstAction(Gain):
    """A delayed gain whose output after setup is k * (start value of its input x): like the predictive
    controller FMU, whose first action comes from the inputs set before fmi2ExitInitializationMode."""

    def __init__(self) -> None:
        super().__init__(feedthrough=False)
        self.initial_feedthrough = {"y": ("x",)}
        self.starts: list[dict] = []

    def setup(self, start_time, parameters, start_values):
        self.starts.append(dict(start_values))
        self.x[:] = float(start_values.get("x", 0.0))
        self.y[:] = self.k * self.x

    def reset(self, parameters=None, start_values=None):
        self.setup(0.0, parameters or {}, start_values or {})


def test_initial_feedthrough_sets_a_component_up_after_its_drivers():
    """Listed first, the controller is still set up after the plant, with the plant's x as its input."""
    plant, controller = Integrator(), FirstAction()
    master = Master([controller, plant], ["plant.x -> controller.x", "controller.y -> plant.u"])
    master.initialize(start_values={"plant": {"x": 2.0}})
    assert controller.starts == [{"x": 2.0}] and master.signal("controller.y") == -1.0
    master.step()
    assert master.signal("plant.x") == 1.0  # the first step applied y = -0.5 * x0
    master.initialize(start_values={"plant": {"x": 4.0}})  # again: a reset with the new start
    assert controller.starts[-1] == {"x": 4.0} and master.signal("controller.y") == -2.0
