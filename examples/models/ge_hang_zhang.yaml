name: non-affine second-order example (Ge, Hang & Zhang)
description: >-
  Ge, Hang & Zhang (1999), "Adaptive neural network control of nonlinear systems by state and
  output feedback", IEEE Trans. SMC-B 29(6), simulation example: x1' = x2,
  x2' = x1^2 + 0.15 u^3 + 0.1 (1 + x2^2) u + sin(0.1 u), y = x1. The input enters non-affinely;
  d x2'/du = 0.45 u^2 + 0.1 (1 + x2^2) + 0.01 cos(0.1 u) > 0, so r = n = 2 (m = 0) everywhere.
states: [x1, x2]
input: u
output: x1
parameters: {}
dynamics:
  x1: x2
  x2: x1**2 + 0.15*u**3 + 0.1*(1 + x2**2)*u + sin(0.1*u)
domain: ["x1 > -5", "x1 < 5", "x2 > -5", "x2 < 5"]
initial_state: [0, 0]
