# hospital: two wards, each a ring corridor around a courtyard, joined by a connecting
# corridor through the main lobby L (entrance ENT to the south). Patient-room doors open
# off the outer sides of the rings; ward A has a door into its courtyard (at AX). North of
# ward B a long corridor leads to the theatres (T), north of ward A's corner AW2 a short
# stub to the pharmacy (AP). The two rings are alike, so their junctions and corners look
# alike from the inside: five groups of corridors are known to be equally long
# (equal_length). 21 corridors, 3-20 m; the true lengths are in truth.csv, beside this file.
#
#                                                                          T (doors N, E, W)
#                                                                          |
#                                                                          |
#                                                                          |
#                                                                          |
#                                                                          t1
#                                                                          |
#          (door N)                                                        |
#             AP                                                           |
#              p1           (door N)                                       |
#             AW2-----a6-------AN----a5----AE2                 BW2--b3----BN---b4---BE2
#              |                            |                   |                    |
#              a7                           a4                  b2                   |
#              |    courtyard A             |                   |   courtyard B      b5
#    (door W) AW                            |     (door N)      |                    |
#              |                  (door W) AX---l1----L---l2---BX                    |
#              |                            |         e1        |                    |
#              a8                           a3        |         b1                  BE (door E)
#              |                            |        ENT        |                    b6
#              |                            |     (door S)      |                    |
#             AW1---a1----AS------a2-------AE1                 BW1--b8----BS---b7---BE1
#                      (door S)                                        (door S)
name: hospital
nodes:
  AW1: {}
  AS: {openings: [S]}
  AE1: {}
  AX: {openings: [W]}
  AE2: {}
  AN: {openings: [N]}
  AW2: {}
  AW: {openings: [W]}
  AP: {openings: [N]}
  L: {openings: [N]}
  ENT: {openings: [S]}
  BW1: {}
  BX: {}
  BW2: {}
  BN: {}
  BE2: {}
  BE: {openings: [E]}
  BE1: {}
  BS: {openings: [S]}
  T: {openings: [N, E, W]}
corridors:
  a1: {from: AW1, to: AS, heading: E}
  a2: {from: AS, to: AE1, heading: E}
  a3: {from: AE1, to: AX, heading: N}
  a4: {from: AX, to: AE2, heading: N}
  a5: {from: AE2, to: AN, heading: W}
  a6: {from: AN, to: AW2, heading: W}
  a7: {from: AW2, to: AW, heading: S}
  a8: {from: AW, to: AW1, heading: S}
  p1: {from: AW2, to: AP, heading: N}
  l1: {from: AX, to: L, heading: E}
  l2: {from: L, to: BX, heading: E}
  e1: {from: L, to: ENT, heading: S}
  b1: {from: BW1, to: BX, heading: N}
  b2: {from: BX, to: BW2, heading: N}
  b3: {from: BW2, to: BN, heading: E}
  b4: {from: BN, to: BE2, heading: E}
  b5: {from: BE2, to: BE, heading: S}
  b6: {from: BE, to: BE1, heading: S}
  b7: {from: BE1, to: BS, heading: W}
  b8: {from: BS, to: BW1, heading: W}
  t1: {from: BN, to: T, heading: N}
equal_length:
  - [a1, a5]
  - [a2, a6]
  - [a3, a4, b1, b2]
  - [l1, l2]
  - [b3, b4, b7, b8]
