"""FMU ``InputShaper``: ZV / ZVD / ZVDD input shaper (MODEL.md §5c).

Direct feedthrough (``A_0 u``) plus the exactly kept input history; see
``quadload.control.shaper`` for how the history is read between
communication points (``interpolation`` 0: held input, exact; 1: linear).
"""
from pythonfmu import Fmi2Slave

from quadload.components import slave
from quadload.components.slave import input_, output, parameter
from quadload.control import shaper

VARIABLES = (
    parameter("omega", 3.132091952673165, "rad/s", "design natural frequency (sqrt(g/l), l = 1 m)"),
    parameter("zeta", 0.273, "1", "design damping ratio"),
    parameter("order", 3, "1", "1: ZV, 2: ZVD, 3: ZVDD", type="Integer"),
    parameter("u_initial", 0.0, "1", "input before the start time"),
    parameter("interpolation", shaper.HOLD, "1",
              "history between communication points, 0: held input (exact), 1: linear",
              type="Integer"),
    input_("u", 0.0, "1", "signal to shape"),
    output("y", "1", "shaped signal", depends=("u",)),
)


@slave.component(VARIABLES)
class InputShaper(Fmi2Slave):
    description = "ZV/ZVD/ZVDD input shaper y(t) = sum A_i u(t - t_i)"

    def _setup(self):
        self._time = 0.0

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._time = start_time

    def _configure(self):
        amplitudes, times = shaper.impulses(self.omega, self.zeta, self.order)
        self._filter = shaper.ShapingFilter(amplitudes, times, self.u_initial, self.interpolation)

    def _evaluate(self):
        self.y = self._filter.output(self._time, self.u)

    def do_step(self, current_time, step_size):
        self._filter.commit(current_time, self.u, step_size)
        self._time = current_time + step_size
        self._stale = True
        return True
