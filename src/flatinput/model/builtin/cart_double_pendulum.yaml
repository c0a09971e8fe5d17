name: cart with a double pendulum
description: >-
  Cart (mass M) pushed by a force u, carrying two point-mass pendulums in series
  (m1 on a rod l1, m2 on a rod l2; angles from the downward vertical); output the
  cart position. The scale case: six states, trigonometric coupling.
states: [p, th1, th2, v, w1, w2]
input: u
output: p
parameters:
  M: 1.0
  m1: 0.5
  m2: 0.5
  l1: 0.5
  l2: 0.5
  g: 9.81
# The accelerations are M(q)^-1 (forces) with det M(q) = l1^2 l2^2 m2 D written out;
# tests check them against a numeric solve of the Lagrangian mass matrix.
dynamics:
  p: v
  th1: w1
  th2: w2
  v: >-
    (m1*(m1 + m2)*(g*cos(th1) + l1*w1**2)*sin(th1) + l2*m1*m2*w2**2*sin(th1)*cos(th1 - th2)
    + (m1 + m2*sin(th1 - th2)**2)*u)
    / (m1*(M + (m1 + m2)*sin(th1)**2) + M*m2*sin(th1 - th2)**2)
  w1: >-
    (g*(-2*M*m1*sin(th1) - M*m2*sin(th1) - M*m2*sin(th1 - 2*th2) - 2*m1**2*sin(th1)
    - 2*m1*m2*sin(th1)) + u*(-2*m1*cos(th1) - m2*cos(th1) + m2*cos(th1 - 2*th2))
    + w1**2*(-M*l1*m2*sin(2*(th1 - th2)) - l1*m1**2*sin(2*th1) - l1*m1*m2*sin(2*th1))
    + w2**2*(-2*M*l2*m2*sin(th1 - th2) - l2*m1*m2*sin(th1 - th2) - l2*m1*m2*sin(th1 + th2)))
    / (2*l1*(m1*(M + (m1 + m2)*sin(th1)**2) + M*m2*sin(th1 - th2)**2))
  w2: >-
    (M*l2*m2*w2**2*sin(2*(th1 - th2)) + g*(m1 + m2)*M*(sin(2*th1 - th2) - sin(th2))
    + u*(m1 + m2)*(cos(2*th1 - th2) - cos(th2)) + 2*M*l1*(m1 + m2)*w1**2*sin(th1 - th2))
    / (2*l2*(m1*(M + (m1 + m2)*sin(th1)**2) + M*m2*sin(th1 - th2)**2))
initial_state: [0, 0.1, -0.1, 0, 0, 0]
