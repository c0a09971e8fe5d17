name: ball and beam
description: Hauser, Sastry and Kokotovic (1992); ball position r on a beam of angle theta.
states: [r, v, theta, w]
input: u
output: r
parameters:
  B: 0.7143
  G: 9.81
dynamics:
  r: v
  v: B*(r*w**2 - G*sin(theta))
  theta: w
  w: u
domain: ["theta > -pi/2", "theta < pi/2"]
initial_state: [0.5, 0, 0, 0]
