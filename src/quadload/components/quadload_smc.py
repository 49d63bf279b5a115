"""FMU ``HorizontalSMC``: sliding mode control of position and swing
(MODEL.md §2). Stateless, direct feedthrough; refuses (error, never NaN) when
``fz <= 0`` or the surface is singular."""
from pythonfmu import Fmi2Slave

from quadload.components import slave
from quadload.components.slave import input_, output, parameter
from quadload.control import model, smc

_INPUTS = ("x", "dx", "alpha", "dalpha", "fz", "x_ref", "dx_ref", "ddx_ref")

VARIABLES = (
    parameter("M", 1.0, "kg", "model quadrotor mass"),
    parameter("m", 0.4, "kg", "model payload mass"),
    parameter("l", 1.0, "m", "model cable length"),
    parameter("g", 9.81, "m/s2", "gravitational acceleration"),
    parameter("k_lambda", 1.0, "1", "closed-loop pole -k_lambda*sqrt(g/l) (triple)", tunable=True),
    parameter("eta1", 1.0, "1/s", "linear reaching gain", tunable=True),
    parameter("eta2", 0.01, "m/s2", "switching gain", tunable=True),
    parameter("phi", 0.0, "m/s", "boundary layer of the switching term (0: sign)", tunable=True),
    input_("x", 0.0, "m", "horizontal position"),
    input_("dx", 0.0, "m/s", "horizontal velocity"),
    input_("alpha", 0.0, "rad", "payload swing angle"),
    input_("dalpha", 0.0, "rad/s", "swing rate"),
    input_("fz", 13.734, "N", "vertical thrust component"),
    input_("x_ref", 0.0, "m", "horizontal position reference"),
    input_("dx_ref", 0.0, "m/s", "horizontal velocity reference"),
    input_("ddx_ref", 0.0, "m/s2", "horizontal acceleration reference"),
    output("fx", "N", "horizontal thrust component", depends=_INPUTS),
    output("sigma", "m/s", "sliding variable", depends=_INPUTS),
    output("c1", "1/s", "surface coefficient of the position error", depends=("fz",)),
    output("c2", "m/s", "surface coefficient of the swing angle", depends=("fz",)),
    output("c3", "m", "surface coefficient of the swing rate", depends=("fz",)),
)


@slave.component(VARIABLES)
class HorizontalSMC(Fmi2Slave):
    description = "Sliding mode controller for horizontal position and payload swing"

    def _configure(self):
        model.check_model_parameters(self.M, self.m, self.l, self.g)
        smc.check_parameters(self.k_lambda, self.eta1, self.eta2, self.phi)
        self._pole = smc.pole(self.k_lambda, self.g, self.l)

    def _evaluate(self):
        self.fx, self.sigma, self.c1, self.c2, self.c3 = smc.control(
            self.M, self.m, self.l, self._pole, self.eta1, self.eta2, self.phi,
            self.x - self.x_ref, self.dx - self.dx_ref, self.alpha, self.dalpha, self.fz,
            self.ddx_ref)
