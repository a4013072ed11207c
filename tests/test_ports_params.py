"""The port declaration and parameter validation shared by every core."""
import numpy as np
import pytest

from gyroalign_components.common.core import Core, ParameterError
from gyroalign_components.common.ports import Port, signal_names


class Toy(Core):
    PORTS = (
        Port("gain", "parameter", "gain", start=2.0),
        Port("bias", "parameter", "bias", unit="rad/s", shape=(3,), start=(0.0, 0.0, 0.0)),
        Port("n", "parameter", "count", type="Integer", unit="", start=3),
        Port("u", "input", "in", unit="rad/s", shape=(3,), start=(0, 0, 0)),
        Port("y", "output", "out", unit="rad/s", shape=(3,), start=(0, 0, 0)),
    )

    def _configure(self):
        self.require_positive("gain")

    def reset(self):
        self.y = np.zeros(3)

    def step(self, t, dt, u):
        self.y = self.p["gain"] * u + self.p["bias"]
        return self.y


def test_structured_names():
    assert signal_names(Toy.PORTS, "input") == ["u[1]", "u[2]", "u[3]"]
    m = Port("M", "parameter", "matrix", shape=(2, 2), start=((1, 0), (0, 1)))
    assert m.scalar_names() == ["M[1,1]", "M[1,2]", "M[2,1]", "M[2,2]"]
    assert m.scalar_starts() == [1, 0, 0, 1]


@pytest.mark.parametrize(
    "kw, name",
    [({"gain": -1.0}, "gain"), ({"gain": float("nan")}, "gain"), ({"bias": [1, 2]}, "bias"),
     ({"n": 2.5}, "n"), ({"gian": 1.0}, "gian")],
)
def test_bad_parameters_are_named(kw, name):
    with pytest.raises(ParameterError, match=rf"parameter {name}(\[[0-9,]+\])?="):
        Toy(**kw)


def test_state_round_trip():
    t = Toy(gain=3.0)
    s = t.get_state()
    t.step(0, 0.01, np.ones(3))
    t.set_state(s)
    assert np.all(t.y == 0)


def test_value_errors_cross_a_process_pool_whole():
    """A ParameterError or InputError raised in a pool worker reaches the caller with its message and
    fields (an unpicklable exception would hang multiprocessing.Pool's result thread)."""
    import multiprocessing
    import pickle

    from gyroalign_components.common.core import InputError

    for e in (ParameterError("fk_lead_threshold", np.zeros(3), "a scalar"), InputError("rate[1]", 1e9, "> 50")):
        back = pickle.loads(pickle.dumps(e))
        assert type(back) is type(e) and str(back) == str(e) and back.name == e.name and back.reason == e.reason
    with multiprocessing.get_context("fork").Pool(1) as pool, pytest.raises(ParameterError, match="gain=-1: must"):
        pool.apply(_raise, ())


def _raise():
    raise ParameterError("gain", -1, "must be > 0")
