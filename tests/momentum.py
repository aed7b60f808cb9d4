"""The closed loop's forward-momentum balance, shared by the tests that check an external force
(a push, the handrail) against it."""

import numpy as np


def com_velocity(model, x) -> float:
    """Forward velocity of the centre of mass at the plant state ``x``."""
    context = model.plant.CreateDefaultContext()
    model.plant.SetPositionsAndVelocities(context, x)
    return model.plant.CalcCenterOfMassTranslationalVelocityInWorld(context)[0]


def external_impulse(loop, logs, t0: float, t1: float) -> tuple[float, int, int]:
    """(M Δv_com − ∫ Σ f_x,ground dt, k0, k1) from the logged state at the samples k0, k1 nearest
    above ``t0``, ``t1``: the impulse of everything but the ground. The contact forces are logged
    per plant step, sample k holding the step that ends at t_k, so samples k0+1 … k1 are what
    acted from x(t_k0) to x(t_k1)."""
    t, x = logs["state"]
    k0, k1 = np.searchsorted(t, [t0, t1])
    model = loop.station.model
    ground = logs["contact_forces"][1][0::2].sum(axis=0)[k0 + 1:k1 + 1].sum() * model.plant.time_step()
    momentum = model.total_mass() * (com_velocity(model, x[:, k1]) - com_velocity(model, x[:, k0]))
    return momentum - ground, int(k0), int(k1)
