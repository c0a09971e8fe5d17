name: DC-DC boost converter, output voltage
description: >-
  Averaged model of the boost converter (Sira-Ramirez & Silva-Ortigoza 2006, Control Design
  Techniques in Power Electronics Devices, Springer, ch. 2): x1 = inductor current iL (A),
  x2 = capacitor voltage vC (V), u = duty ratio in [0, 1). Vin = 15 V, L = 20 mH, C = 20 uF,
  R = 30 ohm. With y = vC the output is non-minimum phase: at vC = 30 V, u = 0.5, iL = 2 A, the
  internal dynamics (the compensator) have an unstable eigenvalue, so vC cannot be tracked by
  inverting the compensator forward; stable inversion gives the bounded duty ratio.
states: [x1, x2]
input: u
output: x2
parameters: {Vin: 15, L: 0.02, C: 2.0e-5, R: 30}
dynamics:
  x1: (-(1 - u)*x2 + Vin)/L
  x2: ((1 - u)*x1 - x2/R)/C
domain: ["x1 > 0.1", "x1 < 20", "x2 > 1", "x2 < 100"]
initial_state: [2, 30]
operating_input: 0.5
