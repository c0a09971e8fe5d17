name: variable-length pendulum
description: The seed paper's example; non-flat, relative degree jumps at x1 = 0 or u = 0.
states: [x1, x2, x3]
input: u
output: x1
parameters: {}
dynamics:
  x1: x2
  x2: -cos(x3) + x1*u**2
  x3: u
alpha: sin(x3)**2
domain: ["x3 > 0", "x3 < pi"]
initial_state: [0, 0, pi/2]
