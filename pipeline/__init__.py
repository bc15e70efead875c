"""growbw's library: passive distance learning for robot navigation (Koenig & Simmons 1996).

One subpackage per part, layered so that each imports only those below it:

| part           | what it holds                                                          |
|----------------|------------------------------------------------------------------------|
| `fleet`        | the nightly fleet learner, its ledger and health, the Dask cluster       |
| `results`      | learned tables, evaluation, the DuckDB catalog, pictures and exports     |
| `learn`        | forward-backward kernels, the E-step engine, Baum-Welch, GROW-BW, localisation |
| `discretise`   | from odometry and range data to action and feature reports              |
| `sim`          | the simulated building, robot and sensors; traces sampled from a POMDP    |
| `model`        | the topological map, the POMDP compiler, parameters, traces             |
| `logs`         | reading and writing robot logs (MCAP, ROS 2 bags, ROS 1 bags)            |

Beside them, the foundation every part may use: `errors` (one exception hierarchy),
`settings` (plain-data options of a run), `tables` (Arrow schemas, atomic writes),
`hashing` (content hashes) and `progress` (progress lines on a terminal).
"""
