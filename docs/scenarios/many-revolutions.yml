# Many revolutions and the half revolution: the transfers a low-thrust user writes down first
# (issue "Many revolutions"). Circle to circle; theta_f means what it says: 15.558 rad is two whole
# revolutions and 3.0 rad more, so the reference is the 2-revolution Lambert arc.
#   .venv/bin/orbit-env evaluate --scenario-file docs/scenarios/many-revolutions.yml --protocol strict \
#       --json docs/many-revolutions.json
# The tests fly the same file (tests/many_revolutions.py).
scenarios:
  - name: multi-rev
    description: "2.5 revolutions, 7000 -> 7400 km, 0.01 g"
    initial_state: [7000.0, 0.0, 0.0, 0.001078007612872506]
    target_state: [7400.0, 15.558, 0.0, 0.0009917936154971079]
    t_f: 15055.0
    thrust_limit_g: 0.01
    control_step: 10.0
    max_integration_step: 10.0
  - name: phasing
    description: "phasing on 7000 km: one turn and 0.3 rad ahead, 0.05 g"
    initial_state: [7000.0, 0.0, 0.0, 0.001078007612872506]
    target_state: [7000.0, 6.583185307179586, 0.0, 0.001078007612872506]
    t_f: 5829.0
    thrust_limit_g: 0.05
    control_step: 10.0
    max_integration_step: 10.0
  - name: half-rev
    description: "half a revolution (theta_f = pi exactly, the Hohmann geometry), 6600 -> 6800 km, 0.05 g"
    initial_state: [6600.0, 0.0, 0.0, 0.001177478496245905]
    target_state: [6800.0, 3.141592653589793, 0.0, 0.0011259147763845406]
    t_f: 2728.9349840957043
    thrust_limit_g: 0.05
    control_step: 10.0
    max_integration_step: 10.0
  - name: spiral-raise
    description: "the 2.5-revolution raise with the polar angle free (orbit to orbit), 0.01 g"
    initial_state: [7000.0, 0.0, 0.0, 0.001078007612872506]
    target_state: [7400.0, 15.558, 0.0, 0.0009917936154971079]
    enforced: [r, r_dot, theta_dot]
    t_f: 15055.0
    thrust_limit_g: 0.01
    control_step: 10.0
    max_integration_step: 10.0
