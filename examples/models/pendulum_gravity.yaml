name: variable-length pendulum with gravity g
description: The seed paper's pendulum with its gravity constant as a parameter (the paper takes g = 1, normed units), so that a plant may have another g than the controller.
states: [x1, x2, x3]
input: u
output: x1
measured: [x1]
parameters:
  g: 1.0
dynamics:
  x1: x2
  x2: -g*cos(x3) + x1*u**2
  x3: u
alpha: sin(x3)**2
domain: ["x3 > 0", "x3 < pi"]
initial_state: [0, 0, pi/2]
