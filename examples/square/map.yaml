# square: a twin of the kind of building real logs come from (like the ACES floor of the
# real data set): a square of long corridors with a cross in it, 3 east-west and 3
# north-south runs through 9 junctions, corridors 15-21 m long (longer than the paper's
# [2, 14]). The corners are plain L-bends, so `--building bends` or `real` can cut them
# diagonally; doors at the middle of each side. Every corridor of a row (or column) of
# the square is as long as its neighbours', which the map declares as equality groups, as
# a person reading the floor plan would. The true lengths are in truth.csv, beside this
# file.
#
#           (door N)
#   NW --n1-- N --n2-- NE
#   |         |         |
#   w1        m1        e1
#   |         |         |
#   W  --c1-- C --c2-- E  (door E)
#   |         |         |
#   w2        m2        e2
#   |         |         |
#   SW --s1-- S --s2-- SE
#           (door S)
name: square
nodes:
  NW: {}
  N: {openings: [N]}
  NE: {}
  W: {openings: [W]}
  C: {}
  E: {openings: [E]}
  SW: {}
  S: {openings: [S]}
  SE: {}
corridors:
  n1: {from: NW, to: N, heading: E}
  n2: {from: N, to: NE, heading: E}
  c1: {from: W, to: C, heading: E}
  c2: {from: C, to: E, heading: E}
  s1: {from: SW, to: S, heading: E}
  s2: {from: S, to: SE, heading: E}
  w1: {from: W, to: NW, heading: N}
  w2: {from: SW, to: W, heading: N}
  m1: {from: C, to: N, heading: N}
  m2: {from: S, to: C, heading: N}
  e1: {from: E, to: NE, heading: N}
  e2: {from: SE, to: E, heading: N}
equal_length:
  - [n1, c1, s1]
  - [n2, c2, s2]
  - [w1, m1, e1]
  - [w2, m2, e2]
