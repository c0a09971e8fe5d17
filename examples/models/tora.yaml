name: TORA, translational oscillator with a rotational actuator
description: >-
  The nonlinear benchmark of Bupp, Bernstein & Coppola (1998, Int. J. Robust Nonlinear Control
  8:307), normalised: x1 = cart position, x2 = its velocity, x3 = the proof-mass angle, x4 = its
  rate, u = the torque on the proof mass, coupling eps = 0.2; y = x1. At rest the cart must be
  at x1 = 0 (x1 (1 - eps^2 cos^2 x3) = 0), and then every angle x3 is an equilibrium: a
  continuum, with det Q = 0 along it (the cart at rest does not see the angle).
states: [x1, x2, x3, x4]
input: u
output: x1
parameters: {eps: 0.2}
dynamics:
  x1: x2
  x2: (-x1 + eps*x4**2*sin(x3) - eps*cos(x3)*u)/(1 - eps**2*cos(x3)**2)
  x3: x4
  x4: (eps*cos(x3)*(x1 - eps*x4**2*sin(x3)) + u)/(1 - eps**2*cos(x3)**2)
initial_state: [0.1, 0, 0, 0]
