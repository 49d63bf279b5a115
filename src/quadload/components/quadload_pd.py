"""FMU ``HorizontalPD``: horizontal PD with feedback linearisation
(MODEL.md §5a, the paper's eq. 36). Stateless, direct feedthrough."""
from pythonfmu import Fmi2Slave

from quadload.components import slave
from quadload.components.slave import input_, output, parameter
from quadload.control import model, pd

_INPUTS = ("x", "dx", "alpha", "dalpha", "fz", "x_ref", "dx_ref", "ddx_ref")

VARIABLES = (
    parameter("M", 1.0, "kg", "model quadrotor mass"),
    parameter("m", 0.4, "kg", "model payload mass"),
    parameter("l", 1.0, "m", "model cable length"),
    parameter("kpx", 1.0, "1/s2", "position gain", tunable=True),
    parameter("kdx", 2.0, "1/s", "velocity gain", tunable=True),
    input_("x", 0.0, "m", "horizontal position"),
    input_("dx", 0.0, "m/s", "horizontal velocity"),
    input_("alpha", 0.0, "rad", "payload swing angle"),
    input_("dalpha", 0.0, "rad/s", "swing rate"),
    input_("fz", 13.734, "N", "vertical thrust component"),
    input_("x_ref", 0.0, "m", "horizontal position reference"),
    input_("dx_ref", 0.0, "m/s", "horizontal velocity reference"),
    input_("ddx_ref", 0.0, "m/s2", "horizontal acceleration reference"),
    output("fx", "N", "horizontal thrust component", depends=_INPUTS),
)


@slave.component(VARIABLES)
class HorizontalPD(Fmi2Slave):
    description = "Horizontal PD controller with feedback linearisation (paper eq. 36)"

    def _configure(self):
        model.check_model_parameters(self.M, self.m, self.l)
        pd.check_parameters(self.kpx, self.kdx)

    def _evaluate(self):
        self.fx = pd.control(self.M, self.m, self.l, self.kpx, self.kdx, self.x - self.x_ref,
                             self.dx - self.dx_ref, self.alpha, self.dalpha, self.fz, self.ddx_ref)
