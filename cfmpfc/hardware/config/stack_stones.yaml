# ALIP MPFC + OSC over the table-5.1 stepping stones (`cfmpfc sim mpfc --terrain stones --seed 2`):
# dispatcher, estimator, MPFC, OSC and ground-truth footholds in one supervisor.
#   cfmpfc run robot-sim --config stack_stones.yaml &
#   cfmpfc run stack --config stack_stones.yaml
# Gains: thesis appendix B, simulation column (tables B.1 and B.3); every setting not
# listed keeps its default in cfmpfc.control.walking.WalkingSettings.
lcm_url: memq://            # one supervisor, loops in threads; --lcm-url for a robot network
terrain: {builder: stones, seed: 2, d_min: 0.5}
processes:
  dispatcher:
    robot_address: 127.0.0.1
    robot_port: 25000
    local_port: 25001
    ground_truth_port: 25002    # robot-sim's side channel; remove on a robot
    watchdog_timeout: 3.0       # s (wall): lockstep robot-sim on a loaded machine (0.5 s fired under load); a robot keeps 0.05
    velocity_limit_scale: 1.5   # x the motors' no-load joint speeds
  estimator:
    mode: ground_truth          # the pelvis from robot-sim's side channel, joints from packets
  perception:
    mode: ground_truth
    rate_hz: 30.0
  mpfc:
    command: [0.375, 0.0, 0.0]  # vx, vy, yaw rate until a WALK_COMMAND arrives
    walking: &walking           # cfmpfc.control.walking.WalkingSettings
      rate_hz: 1000.0           # OSC
      mpfc_rate_hz: 100.0       # ALIP MPFC, robot time
      mpfc:                     # cfmpfc.control.mpfc.ControllerSettings; the fields given
                                # override the walking controller's own MPFC settings
        solver: miqp            # our branch and bound
        mpfc:                   # table B.1 (simulation)
          horizon: 2
          t_ss: 0.3
          t_ds: 0.1
          t_ss_min: 0.27
          t_ss_max: 0.33
          height: 0.85
          mass: robot           # Cassie's own mass from the model
          step_width: 0.15
          w_T: 100.0
          w_u: 0.01
          u_max: 22.0
          Q: [10.0, 10.0, 5.0, 5.0]
          Q_N: [1000.0, 1000.0, 20.0, 20.0]
          R: [25.0, 25.0, 0.0]
          com_pos_limit: [0.4, 0.4]
          com_vel_limit: [2.5, 1.5]
          soft_cost: 1000.0
          big_m: 10.0
      osc:                      # cfmpfc.control.osc.OscSettings
        friction: 0.8
        w_soft_contact: 80000.0
        w_input_smoothing: 0.001
        w_lambda: 1.0e-05
        w_ankle: 10.0
      gains:                    # table B.3 (simulation): W, Kp, Kd per output row
        toe: {W: [1.0], Kp: [1500.0], Kd: [10.0]}
        hip_yaw: {W: [2.0], Kp: [100.0], Kd: [4.0]}
        com: {W: [0.0, 0.0, 10.0], Kp: [0.0, 0.0, 80.0], Kd: [0.0, 0.0, 10.0]}
        pelvis: {W: [2.0, 4.0, 0.02], Kp: [200.0, 200.0, 0.0], Kd: [10.0, 10.0, 10.0]}
        swing_foot: {W: [4.0, 4.0, 2.0], Kp: [400.0, 400.0, 400.0], Kd: [20.0, 20.0, 25.0]}
      swing: {clearance: 0.10}            # c of 5.2.2 (SwingSettings; thesis 0.15, see control/swing.py)
  osc:
    controller: osc
    gains: *walking             # the same walking settings as the MPFC's
    plan_timeout: 0.1           # s (robot time) a plan may age before the OSC damps
    stop_after: 0.5             # s (robot time) of damping before it stops
    command: [0.375, 0.0, 0.0]
supervisor:
  restart_limit: 5
  restart_backoff: 0.2
  hang_timeout: 2.0
