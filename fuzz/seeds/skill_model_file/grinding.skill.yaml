# workcell skill model: a Gaussian mixture over inputs then outputs (docs/learning.md)
format: workcell-skill-model
version: 1
name: grinding
frame: base_link
seq: 7
utime: 0
input_dim: 2
output_dim: 1
variable_names: [x, y, fz]
weights: [1.0]
means:
- [0.4, 0.0, 10.0]
covariances:
- - [0.01, 0.0, 0.01]
  - [0.0, 0.01, 0.0]
  - [0.01, 0.0, 1.01]
