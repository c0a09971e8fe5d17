name: chemostat with Haldane kinetics, biomass output
description: >-
  Continuous bioreactor with substrate inhibition (Andrews 1968, Biotechnol. Bioeng. 10:707;
  Bastin & Dochain 1990, On-line Estimation and Adaptive Control of Bioreactors, Elsevier):
  X = biomass, S = substrate (g/l), u = D the dilution rate (1/h), growth
  mu(S) = mu_m S / (Ks + S + S^2/Ki), yield Y, feed S_in. With y = X the observability matrix
  of the drift (a batch reactor, D = 0) is singular where mu'(S) = 0, at S = sqrt(Ks Ki) = 2:
  the equilibrium holding X = Y (S_in - 2) = 4 lies on det Q = 0, where no flat input exists,
  although its internal dynamics are stable.
states: [X, S]
input: D
output: X
parameters: {mu_m: 0.5, Ks: 1.0, Ki: 4.0, Y: 0.5, S_in: 10.0}
dynamics:
  X: mu_m*S/(Ks + S + S**2/Ki)*X - D*X
  S: -mu_m*S/(Ks + S + S**2/Ki)*X/Y + D*(S_in - S)
domain: ["X > 0", "S > 0", "S < S_in"]
initial_state: [3, 4]
operating_input: 0.2
