"""The SSP reader: systems, bindings, externals, annotations, and one clear error per bad file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim_components import Gain, Integrator
from fmu.errors import UserError
from fmu.cosim.ssp import PYTHON_COMPONENTS, load_system, read_system, register_python_component

HEAD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="1.0" name="loop"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
    xmlns:usv="urn:usv-berthing:ssp">
"""

SYSTEM = """  <ssd:System name="loop">
    <ssd:Connectors>
      <ssd:Connector name="push" kind="input"><ssc:Real/></ssd:Connector>
      <ssd:Connector name="state" kind="output"><ssc:Real/></ssd:Connector>
    </ssd:Connectors>
    <ssd:ParameterBindings>
      <ssd:ParameterBinding>
        <ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="p">
            <ssv:Parameters>
              <ssv:Parameter name="plant.gain"><ssv:Real value="{gain}"/></ssv:Parameter>
              <ssv:Parameter name="plant.x"><ssv:Real value="1.0"/></ssv:Parameter>
            </ssv:Parameters>
          </ssv:ParameterSet>
        </ssd:ParameterValues>
      </ssd:ParameterBinding>
    </ssd:ParameterBindings>
    <ssd:Connections>
{connections}
    </ssd:Connections>
    <ssd:Annotations>
      <ssc:Annotation type="org.usv-berthing.python-components">
        <usv:PythonComponents>
          <usv:Component name="plant" kind="test-integrator"/>
          <usv:Component name="controller" kind="{controller_kind}"/>
          <usv:Component name="pusher" kind="test-integrator"/>
        </usv:PythonComponents>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="{stop}">
    <ssd:Annotations>
      <ssc:Annotation type="org.usv-berthing.master"><usv:Master stepSize="{step}"/></ssc:Annotation>
    </ssd:Annotations>
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""

CONNECTIONS = """      <ssd:Connection startElement="plant" startConnector="x" endElement="controller" endConnector="x"/>
      <ssd:Connection startElement="controller" startConnector="y" endElement="plant" endConnector="u"/>
      <ssd:Connection startConnector="push" endElement="pusher" endConnector="u"/>
      <ssd:Connection startElement="plant" startConnector="x" endConnector="state"/>"""


@pytest.fixture(autouse=True, scope="module")
def test_kinds():
    register_python_component("test-integrator", lambda name, attrs, folder, where: Integrator(name))
    register_python_component("test-gain", lambda name, attrs, folder, where: Gain(name, k=float(attrs.get("k", -0.5))))
    yield
    PYTHON_COMPONENTS.pop("test-integrator")
    PYTHON_COMPONENTS.pop("test-gain")


def write(tmp_path: Path, connections: str = CONNECTIONS, gain: str = "1.0", stop: str = "3", step: str = "1.0",
          controller_kind: str = "test-gain", system: str | None = None) -> Path:
    text = HEAD + (system or SYSTEM).format(connections=connections, gain=gain, stop=stop, step=step, controller_kind=controller_kind)
    path = tmp_path / "loop.ssd"
    path.write_text(text)
    return path


def test_system_reads_components_bindings_externals_and_experiment(tmp_path):
    spec = read_system(write(tmp_path, step="0.5", stop="2"))
    assert [c.name for c in spec.components] == ["plant", "controller", "pusher"]
    assert spec.parameters == {"plant": {"gain": 1.0}}
    assert spec.start_values == {"plant": {"x": 1.0}}
    assert spec.externals == {"push": [("pusher", "u")]}
    assert spec.aliases == {"state": ("plant", "x")}
    assert (spec.start_time, spec.stop_time, spec.step_size) == (0.0, 2.0, 0.5)


def test_loaded_system_runs_with_its_own_parameters_and_default_experiment(tmp_path):
    master = load_system(write(tmp_path, gain="2.0"))
    master.initialize()
    master.set_external(master.external_handle("push"), 3.0)
    rec = master.run()
    np.testing.assert_allclose(rec["time"], [0, 1, 2, 3])
    np.testing.assert_allclose(rec["plant.x"], [1, 0, 0, 0])  # x+ = x + 2 * (-0.5 x): feedthrough controller
    np.testing.assert_allclose(rec["pusher.x"], [0, 3, 6, 9])
    assert master.signal("state") == rec["plant.x"][-1]


def test_caller_parameters_override_the_bindings(tmp_path):
    master = load_system(write(tmp_path, gain="2.0"))
    master.initialize(parameters={"plant": {"gain": 1.0}})
    np.testing.assert_allclose(master.run()["plant.x"], [1, 0.5, 0.25, 0.125])


BAD = [
    ("<ssd:Connection startElement=\"ghost\" startConnector=\"x\" endElement=\"controller\" endConnector=\"x\"/>",
     r"loop\.ssd: ssd:Connection #1 ghost\.x -> controller\.x \(line \d+\): unknown component 'ghost'"),
    ("<ssd:Connection startElement=\"plant\" startConnector=\"q\" endElement=\"controller\" endConnector=\"x\"/>",
     r"ssd:Connection #1 plant\.q -> controller\.x .*component 'plant' has no variable 'q'"),
    ("<ssd:Connection startElement=\"plant\" startConnector=\"x\" endElement=\"controller\" endConnector=\"y\"/>",
     r"controller\.y is an output; a connection ends at an input"),
    ("<ssd:Connection startElement=\"plant\" startConnector=\"x\" endElement=\"controller\" endConnector=\"x\"/>"
     "<ssd:Connection startConnector=\"push\" endElement=\"controller\" endConnector=\"x\"/>",
     r"controller\.x is driven twice"),
    ("<ssd:Connection startElement=\"plant\" startConnector=\"x\" endElement=\"controller\" endConnector=\"x\"/>"
     "<ssd:Connection startElement=\"controller\" startConnector=\"y\" endElement=\"controller\" endConnector=\"x\"/>",
     r"controller\.x is driven twice"),
    ("<ssd:Connection startConnector=\"nowhere\" endElement=\"plant\" endConnector=\"u\"/>",
     r"ssd:Connection #1 nowhere -> plant\.u: the system has no connector 'nowhere'"),
    ("<ssd:Connection startConnector=\"state\" endElement=\"plant\" endConnector=\"u\"/>",
     r"system connector 'state' is an output"),
    ("<ssd:Connection startElement=\"plant\" startConnector=\"x\" endElement=\"controller\" endConnector=\"x\">"
     "<ssc:LinearTransformation factor=\"2\"/></ssd:Connection>",
     r"LinearTransformation is not supported"),
]


@pytest.mark.parametrize(("connections", "message"), BAD)
def test_bad_connections_are_refused_naming_file_and_element(tmp_path, connections, message):
    with pytest.raises(UserError, match=message):
        load_system(write(tmp_path, connections=connections))


def test_algebraic_loop_in_a_file_is_refused(tmp_path):
    path = write(tmp_path)
    text = path.read_text().replace('name="plant" kind="test-integrator"', 'name="plant" kind="test-gain"')
    text = text.replace('name="plant.gain"><ssv:Real value="1.0"/></ssv:Parameter>', 'name="controller.x"><ssv:Real value="0"/></ssv:Parameter>')
    text = text.replace('name="plant.x"><ssv:Real value="1.0"/>', 'name="plant.x"><ssv:Real value="0"/>')
    text = text.replace('startConnector="x" endElement="controller"', 'startConnector="y" endElement="controller"')
    text = text.replace('endElement="plant" endConnector="u"', 'endElement="plant" endConnector="x"')
    text = text.replace('startConnector="x" endConnector="state"', 'startConnector="y" endConnector="state"')
    path.write_text(text)
    with pytest.raises(UserError, match=r"^loop\.ssd: algebraic loop \(direct feedthrough cycle\): .*plant\.y -> controller\.x"):
        load_system(path)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('name="plant.gain"><ssv:Real value="1.0"/>', 'name="plant.gian"><ssv:Real value="1.0"/>', r"component 'plant' has no variable 'gian'"),
        ('name="plant.gain"><ssv:Real value="1.0"/>', 'name="ghost.gain"><ssv:Real value="1.0"/>', r"unknown component 'ghost'"),
        ('name="plant.gain"><ssv:Real value="1.0"/>', 'name="plant.gain"><ssv:Integer value="1"/>', r"'plant.gain' is given as Integer, the variable is Real"),
        ('name="plant.gain"><ssv:Real value="1.0"/>', 'name="plant.gain"><ssv:Real value="fast"/>', r"'fast' is not a number"),
        ('kind="test-gain"', 'kind="pid"', r"usv:Component 'controller': unknown kind 'pid'"),
        ('<usv:Master stepSize="1.0"/>', '<usv:Master stepSize="-1"/>', r"stepSize -1 is outside \[1e-06, 1e\+06\] s"),
        ('<ssd:Connector name="push" kind="input"><ssc:Real/></ssd:Connector>', '<ssd:Connector name="push" kind="input"><ssc:Integer/></ssd:Connector>',
         r"system connector 'push' is Integer, pusher\.u is Real"),
        ('<ssd:Connector name="push" kind="input">', '<ssd:Connector name="push" kind="sideways">', r"loop\.ssd:\d+: not a valid SSP 1\.0 \.ssd: .*kind"),
        ('</ssd:SystemStructureDescription>', '', r"loop\.ssd: not well-formed XML"),
    ],
)
def test_bad_files_are_refused_naming_file_and_element(tmp_path, old, new, message):
    path = write(tmp_path)
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new))
    with pytest.raises(UserError, match=message):
        load_system(path)


def test_missing_file_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match=r"no such system file"):
        load_system(tmp_path / "absent.ssd")


def test_missing_fmu_source_is_a_user_error(tmp_path):
    path = write(tmp_path)
    component = '<ssd:Elements><ssd:Component name="boat" source="boat.fmu"/></ssd:Elements>\n    <ssd:Connections>'
    path.write_text(path.read_text().replace("<ssd:Connections>", component, 1))
    with pytest.raises(UserError, match=r"ssd:Component 'boat': FMU 'boat\.fmu' not found"):
        load_system(path)


def test_step_size_from_libcosims_annotation_when_ours_is_absent(tmp_path: Path) -> None:
    ours = '<ssc:Annotation type="org.usv-berthing.master"><usv:Master stepSize="{step}"/></ssc:Annotation>'
    osp = ('<ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations">'
           '<osp:FixedStepAlgorithm baseStepSize="{step}"/></osp:Algorithm></ssc:Annotation>')
    assert ours in SYSTEM
    path = write(tmp_path, system=SYSTEM.replace(ours, osp), step="0.25")
    assert read_system(path).step_size == 0.25
    path = write(tmp_path, system=SYSTEM.replace(ours, osp.replace("{step}", "2.0") + ours), step="0.5")
    assert read_system(path).step_size == 0.5  # ours wins when both are there
    with pytest.raises(UserError, match=r"osp:FixedStepAlgorithm baseStepSize -1 is outside"):
        read_system(write(tmp_path, system=SYSTEM.replace(ours, osp), step="-1"))
