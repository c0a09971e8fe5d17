name: linear third-order minimum-phase system
description: Transfer function (s + 3)/((s + 1)(s + 2)(s + 4)) in controllable canonical form.
states: [x1, x2, x3]
input: u
output: 3*x1 + x2
parameters: {}
dynamics:
  x1: x2
  x2: x3
  x3: -8*x1 - 14*x2 - 7*x3 + u
initial_state: [0, 0, 0]
