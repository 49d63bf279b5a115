"""FMU ``QuadrotorPendulum``: the plant of MODEL.md §1.

Integrates its 8 states over each communication step with the inputs held
(fixed-step RK4 with ``substeps`` substeps, or scipy's adaptive DOP853).
Outputs ``x … dalpha`` are states and do not depend on the current inputs;
``cable_tension``, ``f1``, ``f2`` do.
"""
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status

from quadload.components import slave
from quadload.components.slave import input_, output, parameter
from quadload.physics import plant

RK4 = 1
DOP853 = 2

_STATE_UNITS = ("m", "m", "rad", "rad", "m/s", "m/s", "rad/s", "rad/s")
_STATE_TEXT = ("horizontal position", "altitude", "pitch angle", "payload swing angle",
               "horizontal velocity", "vertical velocity", "pitch rate", "swing rate")
_INITIAL = tuple(n + "0" for n in plant.STATE_NAMES)

VARIABLES = (
    parameter("M", 1.0, "kg", "quadrotor mass"),
    parameter("m", 0.4, "kg", "payload mass"),
    parameter("l", 1.0, "m", "cable length"),
    parameter("J", 0.01, "kg.m2", "quadrotor pitch inertia"),
    parameter("r", 0.2, "m", "rotor arm (rotor to centre), for f1 and f2"),
    parameter("g", 9.81, "m/s2", "gravitational acceleration"),
    *(parameter(n0, 0.0, u, "initial " + t) for n0, u, t in zip(_INITIAL, _STATE_UNITS, _STATE_TEXT)),
    parameter("integrator", RK4, "1", "1: fixed-step RK4, 2: adaptive DOP853 (needs scipy)", type="Integer"),
    parameter("substeps", 1, "1", "RK4 substeps per communication step", type="Integer"),
    parameter("rtol", 1e-10, "1", "relative tolerance of the adaptive integrator"),
    parameter("stop_on_slack", True, "1", "refuse to step when the cable tension is <= 0", type="Boolean"),
    input_("f", 13.734, "N", "total thrust along the body axis"),
    input_("tau", 0.0, "N.m", "pitch moment"),
    *(output(n, u, t) for n, u, t in zip(plant.STATE_NAMES, _STATE_UNITS, _STATE_TEXT)),
    output("cable_tension", "N", "cable tension (the model needs it > 0)", depends=("f",)),
    output("f1", "N", "force of rotor 1", depends=("f", "tau")),
    output("f2", "N", "force of rotor 2", depends=("f", "tau")),
)

_PARAMETERS = plant.PlantParameters._fields


@slave.component(VARIABLES)
class QuadrotorPendulum(Fmi2Slave):
    description = "Planar quadrotor with a taut-cable suspended payload (X-Z plane)"

    def _setup(self):
        self._state = (0.0,) * 8
        self._started = False
        self._slack_reported = False

    def _configure(self):
        self._p = plant.PlantParameters(*slave.parameters_of(self, _PARAMETERS))
        plant.check_parameters(self._p)
        if self.integrator not in (RK4, DOP853):
            raise ValueError(f"integrator must be 1 (RK4) or 2 (DOP853) (got {self.integrator!r})")
        if self.substeps < 1:
            raise ValueError(f"substeps must be >= 1 (got {self.substeps!r})")
        if not 0.0 < self.rtol < 1.0:
            raise ValueError(f"rtol must be in (0, 1) (got {self.rtol!r})")
        if not self._started:
            self._state = slave.parameters_of(self, _INITIAL)
            self._publish(self._state)

    def exit_initialization_mode(self):
        slave.enter_step_mode(self)
        self._started = True

    def _publish(self, state):
        (self.x, self.z, self.theta, self.alpha,
         self.dx, self.dz, self.dtheta, self.dalpha) = state
        self._stale = True

    def _evaluate(self):
        p = self._p
        self.cable_tension = plant.cable_tension(p, self._state, self.f)
        self.f1, self.f2 = plant.rotor_forces(p, self.f, self.tau)

    def do_step(self, current_time, step_size):
        p = self._p
        state = self._state
        f = self.f
        if self.integrator == RK4:
            # the tension at the start of the step comes with the first RK4 stage
            tension, new = plant.tension_and_rk4_step(p, state, f, self.tau, step_size,
                                                      self.substeps, self.stop_on_slack)
        else:
            tension = plant.cable_tension(p, state, f)
        if not tension > 0.0:
            if self.stop_on_slack:
                self.log(f"cable slack at t = {current_time:.6g} s: tension {tension:.6g} N <= 0; "
                         "the taut-cable model is not valid, step refused", Fmi2Status.error)
                return False
            if not self._slack_reported:
                self.log(f"cable slack at t = {current_time:.6g} s: tension {tension:.6g} N <= 0; "
                         "the taut-cable model is not valid from here on", Fmi2Status.warning)
                self._slack_reported = True
        if self.integrator != RK4:
            new = _adaptive_step(p, state, f, self.tau, step_size, self.rtol)
        total = sum(new)
        if total - total != 0.0:
            self.log(f"state not finite at t = {current_time + step_size:.6g} s: "
                     + ", ".join(f"{n} = {v!r}" for n, v in zip(plant.STATE_NAMES, new)),
                     Fmi2Status.error)
            return False
        self._state = new
        self._publish(new)
        return True


def _adaptive_step(p, state, f, tau, h, rtol):
    from scipy.integrate import solve_ivp
    sol = solve_ivp(lambda t, y: plant.derivatives(p, tuple(y), f, tau), (0.0, h), state,
                    method="DOP853", rtol=rtol, atol=rtol * 1e-2)
    return tuple(float(v) for v in sol.y[:, -1])
