name: linear second-order non-minimum-phase system
description: >-
  Transfer function (1 - s)/((s + 1)(s + 2)) in controllable canonical form: a zero at s = +1, so
  the internal dynamics (the compensator) are unstable. Its stable inversion has a closed form
  (partial fractions: u = -y' - 4 y + 6 int_t^inf exp(t - s) y(s) ds), the check of
  flatinput invert; the textbook case of non-minimum-phase inversion (Devasia, Chen & Paden
  1996, IEEE TAC 41(7)).
states: [x1, x2]
input: u
output: x1 - x2
parameters: {}
dynamics:
  x1: x2
  x2: -2*x1 - 3*x2 + u
initial_state: [0, 0]
