"""FMU ``HorizontalPFLC``: partial feedback linearising controller
(MODEL.md §5b). Stateless, direct feedthrough."""
from pythonfmu import Fmi2Slave

from quadload.components import slave
from quadload.components.slave import input_, output, parameter
from quadload.control import pflc

VARIABLES = (
    parameter("M", 1.0, "kg", "model quadrotor mass"),
    parameter("kp", 1.0, "1/s2", "position gain", tunable=True),
    parameter("kd", 2.65, "1/s", "velocity gain", tunable=True),
    parameter("kalpha", 10.0, "m/s", "swing-rate damping gain", tunable=True),
    input_("x", 0.0, "m", "horizontal position"),
    input_("dx", 0.0, "m/s", "horizontal velocity"),
    input_("alpha", 0.0, "rad", "payload swing angle (not used by this law)"),
    input_("dalpha", 0.0, "rad/s", "swing rate"),
    input_("x_ref", 0.0, "m", "horizontal position reference"),
    input_("dx_ref", 0.0, "m/s", "horizontal velocity reference"),
    output("fx", "N", "horizontal thrust component",
           depends=("x", "dx", "dalpha", "x_ref", "dx_ref")),
)


@slave.component(VARIABLES)
class HorizontalPFLC(Fmi2Slave):
    description = "Partial feedback linearising horizontal controller with swing damping"

    def _configure(self):
        pflc.check_parameters(self.M, self.kp, self.kd, self.kalpha)

    def _evaluate(self):
        self.fx = pflc.control(self.M, self.kp, self.kd, self.kalpha, self.x - self.x_ref,
                               self.dx - self.dx_ref, self.dalpha)
