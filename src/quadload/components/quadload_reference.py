"""FMU ``Reference``: position references for both loops (step, smooth
transfer, periodic X–Z loop). No inputs; outputs at each communication point."""
from pythonfmu import Fmi2Slave

from quadload.components import slave
from quadload.components.slave import output, parameter
from quadload.control import reference

_OUTPUTS = (("x_ref", "m", "horizontal position reference"),
            ("dx_ref", "m/s", "horizontal velocity reference"),
            ("ddx_ref", "m/s2", "horizontal acceleration reference"),
            ("z_ref", "m", "altitude reference"),
            ("dz_ref", "m/s", "vertical velocity reference"),
            ("ddz_ref", "m/s2", "vertical acceleration reference"))
_PARAMETERS = ("mode", "t_start", "x_start", "z_start", "x_amplitude", "z_amplitude", "period")

VARIABLES = (
    parameter("mode", reference.STEP, "1", "1: step, 2: smooth transfer, 3: periodic X-Z loop",
              type="Integer"),
    parameter("t_start", 0.0, "s", "time the reference starts to move"),
    parameter("x_start", 0.0, "m", "horizontal reference before t_start"),
    parameter("z_start", 0.0, "m", "altitude reference before t_start"),
    parameter("x_amplitude", 1.0, "m", "horizontal step / transfer / loop amplitude", tunable=True),
    parameter("z_amplitude", 1.0, "m", "vertical step / transfer / loop amplitude", tunable=True),
    parameter("period", 10.0, "s", "duration of the smooth transfer / period of the loop"),
    *(output(n, u, t) for n, u, t in _OUTPUTS),
)


@slave.component(VARIABLES)
class Reference(Fmi2Slave):
    description = "Reference trajectories for the horizontal and vertical position"

    def _setup(self):
        self._time = 0.0

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._time = start_time

    def _configure(self):
        reference.check_parameters(self.mode, self.period)

    def _evaluate(self):
        (self.x_ref, self.dx_ref, self.ddx_ref,
         self.z_ref, self.dz_ref, self.ddz_ref) = reference.evaluate(
            *slave.parameters_of(self, _PARAMETERS[:1]), self._time,
            *slave.parameters_of(self, _PARAMETERS[1:]))

    def do_step(self, current_time, step_size):
        self._time = current_time + step_size
        self._stale = True
        return True
