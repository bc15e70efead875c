# koenig96: a corridor building in the spirit of Figure 9(A) of Koenig & Simmons (1996).
# 21 corridor segments on a 5 x 4 grid of junctions, 8 equality groups of sizes
# 4, 3, 3, 2, 4, 2, 1, 2 named as in the paper's section 6; parallel corridors and many
# T-junctions that look alike. The true lengths (3-12 m) are in truth.csv, beside this file.
#
#   A4 --c10-- B4 --c9-- C4 --c13-- D4 --c19-- E4
#   |          |         (door S)   |
#  c20        c17                   |
#   |          |                   c16
#   A3 --c6--- B3                   |
#   |          |                    |
#   c4         c7        C3         |
#   |          |         |          |
#   A2 --c3--- B2 --c5-- C2         D2 (door E)
#   |          |         |          |
#  c12        c14       c18        c21
#   |          |         |          |
#   A1 --c1--- B1 --c2-- C1 --c11-- D1 --c15-- E1
name: koenig96
nodes:
  A1: {}
  B1: {}
  C1: {}
  D1: {}
  E1: {}
  A2: {}
  B2: {}
  C2: {}
  D2: {openings: [E]}
  A3: {}
  B3: {}
  C3: {}
  A4: {}
  B4: {}
  C4: {openings: [S]}
  D4: {}
  E4: {}
corridors:
  c1:  {from: A1, to: B1, heading: E}
  c2:  {from: B1, to: C1, heading: E}
  c3:  {from: A2, to: B2, heading: E}
  c4:  {from: A2, to: A3, heading: N}
  c5:  {from: B2, to: C2, heading: E}
  c6:  {from: A3, to: B3, heading: E}
  c7:  {from: B2, to: B3, heading: N}
  c8:  {from: C2, to: C3, heading: N}
  c9:  {from: B4, to: C4, heading: E}
  c10: {from: A4, to: B4, heading: E}
  c11: {from: C1, to: D1, heading: E}
  c12: {from: A1, to: A2, heading: N}
  c13: {from: C4, to: D4, heading: E}
  c14: {from: B1, to: B2, heading: N}
  c15: {from: D1, to: E1, heading: E}
  c16: {from: D2, to: D4, heading: N}
  c17: {from: B3, to: B4, heading: N}
  c18: {from: C1, to: C2, heading: N}
  c19: {from: D4, to: E4, heading: E}
  c20: {from: A3, to: A4, heading: N}
  c21: {from: D1, to: D2, heading: N}
equal_length:
  - [c1, c3, c6, c10]
  - [c2, c5, c9]
  - [c4, c7, c8]
  - [c11, c13]
  - [c12, c14, c18, c21]
  - [c15, c19]
  - [c16]
  - [c17, c20]
