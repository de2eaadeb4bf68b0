"""ServoBackend interface and the make_backend factory."""

import math
import sys
import types

import numpy as np
import pytest

from pantograph_driver import backend as backend_mod
from pantograph_driver.backend import JOINT_NAMES, BackendError, ServoBackend
from pantograph_driver.backend import available_backends, make_backend, register_backend


class Minimal(ServoBackend):
    """The smallest concrete backend: a perfect integrator per joint."""

    name = "minimal"

    def __init__(self, gain: float = 1.0) -> None:
        self.gain = gain
        self.pos = np.zeros(2)
        self.volts = np.zeros(2)
        self.opened = False

    def open(self):
        self.opened = True

    def close(self):
        self.volts = np.zeros(2)
        self.opened = False

    def read_positions(self):
        return self.pos.copy()

    def write_voltages(self, volts):
        self.volts = np.asarray(volts, dtype=float)

    def zero_encoders(self):
        self.pos[:] = 0.0

    def advance(self, dt):
        super().advance(dt)
        self.pos += self.gain * self.volts * dt


@pytest.fixture
def registry(monkeypatch):
    monkeypatch.setattr(backend_mod, "_REGISTRY", dict(backend_mod._registry()))
    return backend_mod._REGISTRY


def test_interface_is_abstract():
    with pytest.raises(TypeError):
        ServoBackend()

    class Partial(ServoBackend):
        def open(self):
            pass

    with pytest.raises(TypeError):
        Partial()


def test_defaults_of_a_concrete_backend():
    b = Minimal()
    assert b.joint_names == JOINT_NAMES == ("servo_a", "servo_b")
    assert b.supports_watchdog is False
    b.arm_watchdog(0.1)  # no-op defaults
    b.kick_watchdog()
    for bad in (0.0, -1e-3, math.nan, math.inf, "0.001", None):
        with pytest.raises(ValueError, match="dt"):
            b.advance(bad)
        with pytest.raises(ValueError, match="timeout_s"):
            b.arm_watchdog(bad)


def test_context_manager_opens_and_closes_even_on_error():
    b = Minimal()
    with pytest.raises(RuntimeError):
        with b:
            assert b.opened
            b.write_voltages([2.0, -1.0])
            b.advance(0.5)
            np.testing.assert_allclose(b.read_positions(), [1.0, -0.5])
            raise RuntimeError("boom")
    assert not b.opened and np.all(b.volts == 0.0)


def test_known_backends():
    assert set(available_backends()) >= {"quanser", "sim"}


def test_unknown_backend_names_the_known_ones():
    with pytest.raises(ValueError) as info:
        make_backend("q8")
    assert "'q8'" in str(info.value) and "quanser" in str(info.value) and "sim" in str(info.value)


def test_bad_parameters_are_value_errors():
    with pytest.raises(ValueError, match="bad parameters for backend 'quanser'"):
        make_backend("quanser", no_such_parameter=1)


def test_missing_sim_module_is_a_clear_backend_error(monkeypatch):
    # None in sys.modules makes the import fail, whether or not pantograph_sim exists.
    monkeypatch.setitem(sys.modules, "pantograph_sim.sim_backend", None)
    with pytest.raises(BackendError) as info:
        make_backend("sim")
    msg = str(info.value)
    assert "backend 'sim'" in msg and "pantograph_sim.sim_backend" in msg
    assert info.value.call == "import pantograph_sim.sim_backend"


def test_sim_backend_is_imported_lazily_by_dotted_path(monkeypatch):
    fake = types.ModuleType("pantograph_sim.sim_backend")
    fake.SimBackend = Minimal
    monkeypatch.setitem(sys.modules, "pantograph_sim.sim_backend", fake)
    b = make_backend("sim", gain=2.5)
    assert isinstance(b, Minimal) and b.gain == 2.5


def test_module_without_the_class_or_with_a_wrong_class(monkeypatch):
    fake = types.ModuleType("pantograph_sim.sim_backend")
    monkeypatch.setitem(sys.modules, "pantograph_sim.sim_backend", fake)
    with pytest.raises(BackendError, match="has no class 'SimBackend'"):
        make_backend("sim")
    fake.SimBackend = dict
    with pytest.raises(BackendError, match="not a ServoBackend subclass"):
        make_backend("sim")


def test_register_backend(registry):
    register_backend("minimal", Minimal)
    assert "minimal" in available_backends()
    assert isinstance(make_backend("minimal"), Minimal)
    register_backend("by_path", "no_such_package_xyz.mod:Cls")
    with pytest.raises(BackendError, match="no_such_package_xyz.mod"):
        make_backend("by_path")
    for bad in ("no_colon", ":Cls", "mod:", 42, dict):
        with pytest.raises(ValueError):
            register_backend("bad", bad)
    with pytest.raises(ValueError):
        register_backend("", Minimal)
    assert "bad" not in available_backends()


def test_backends_come_from_the_installed_entry_points():
    # The driver names no backend it does not own: 'sim' is registered by pantograph_sim's
    # setup.py (entry-point group pantograph.backends), 'quanser' by this package's.
    from importlib.metadata import entry_points
    eps = {ep.name: ep for ep in entry_points(group=backend_mod.ENTRY_POINT_GROUP)}
    assert eps["sim"].value == "pantograph_sim.sim_backend:SimBackend"
    assert eps["sim"].dist.name.replace("-", "_") == "pantograph_sim"
    assert eps["quanser"].dist.name.replace("-", "_") == "pantograph_driver"
    assert set(eps) <= set(available_backends())
    assert not any(isinstance(t, str) and t.startswith("pantograph_sim") and n != "sim"
                   for n, t in backend_mod._registry().items())
