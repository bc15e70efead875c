# hallway: one long east-west office hallway, the case at the end of the paper's section 6
# ("the distances between adjacent office doors and corridors in a long hallway").
# Every office door is a node with an opening on its side (n: north, s: south of the
# hallway); consecutive doors are 2-7 m apart, unevenly. Junction J1 leads north to the
# stairwell, J2 south to the lifts; the hallway ends in a dead end (W0) and a fire door
# (E0). Successful forward moves tell the robot little about where it is: the doors look
# alike, so the learner must count metres. Offices of the two standard widths form the
# equality groups. 50 m of hallway; the true lengths (2-7 m) are in truth.csv, beside this
# file.
#
#                                  S1 (stairwell, door N)
#                                  |
#                                 s1
#          n           n           |     n           n            n      n
#   W0-h1-D1-h2-D2-h3-D3-h4-D4-h5-J1-h6-D5-h7-D6-h8-D7-h9-D8-h10-J2-h11-D9-h12-D10-h13-E0 (door E)
#                s           s     s           s           s      |             s
#                                                                s2
#                                                                 |
#                                                                 S2 (lifts, door S)
name: hallway
nodes:
  W0: {}
  D1: {openings: [N]}
  D2: {openings: [S]}
  D3: {openings: [N]}
  D4: {openings: [S]}
  J1: {openings: [S]}
  D5: {openings: [N]}
  D6: {openings: [S]}
  D7: {openings: [N]}
  D8: {openings: [S]}
  J2: {openings: [N]}
  D9: {openings: [N]}
  D10: {openings: [S]}
  E0: {openings: [E]}
  S1: {openings: [N]}
  S2: {openings: [S]}
corridors:
  h1: {from: W0, to: D1, heading: E}
  h2: {from: D1, to: D2, heading: E}
  h3: {from: D2, to: D3, heading: E}
  h4: {from: D3, to: D4, heading: E}
  h5: {from: D4, to: J1, heading: E}
  h6: {from: J1, to: D5, heading: E}
  h7: {from: D5, to: D6, heading: E}
  h8: {from: D6, to: D7, heading: E}
  h9: {from: D7, to: D8, heading: E}
  h10: {from: D8, to: J2, heading: E}
  h11: {from: J2, to: D9, heading: E}
  h12: {from: D9, to: D10, heading: E}
  h13: {from: D10, to: E0, heading: E}
  s1: {from: J1, to: S1, heading: N}
  s2: {from: J2, to: S2, heading: S}
equal_length:
  - [h3, h9]
  - [h2, h7, h13]
