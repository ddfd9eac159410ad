# CF-MPFC (K 16, N 4, one real-time SQP iteration per tick) + PD and feedforward on flat
# ground (`cfmpfc sim cfmpfc --springs`, a constant 0.5 m/s): dispatcher, estimator, the
# CF-MPFC planner, the tracker and ground-truth footholds in one supervisor.
#   cfmpfc run robot-sim --config stack_cfmpfc.yaml &
#   cfmpfc run stack --config stack_cfmpfc.yaml
# Planner and tracker: thesis appendix D (the planner's own defaults) and eq. 8.30.
lcm_url: memq://
terrain: {builder: flat, length: 22.0, goal_x: 20.0}
processes:
  dispatcher:
    robot_address: 127.0.0.1
    robot_port: 25000
    local_port: 25001
    ground_truth_port: 25002
    watchdog_timeout: 3.0       # s (wall): lockstep robot-sim on a loaded machine (0.5 s fired under load); a robot keeps 0.05
  estimator:
    mode: ground_truth
  perception:
    mode: ground_truth
    rate_hz: 30.0
  cfmpfc:
    command: [0.5, 0.0, 0.0]    # the planner's walking velocity
    walker: &walker             # cfmpfc.control.cfmpfc_walker.CfmpfcWalkerSettings
      planner_hz: 20.0          # CF-MPFC ticks per second of robot time
      iterations: 1             # real-time SQP iterations per tick
      rate_hz: 2000.0           # PD + feedforward
      gains:                    # per leg: hip roll, hip yaw, hip pitch, knee, toe
        kp: [1000.0, 500.0, 1000.0, 1000.0, 300.0]
        kd: [15.0, 10.0, 15.0, 15.0, 8.0]
  osc:
    controller: pd              # PD + feedforward on CFMPFC_OUTPUT
    gains: *walker
    plan_timeout: 0.15          # s (robot time): three planner periods
    stop_after: 0.3
    command: [0.5, 0.0, 0.0]
supervisor:
  restart_limit: 5
  restart_backoff: 0.2
  hang_timeout: 5.0             # a CF-MPFC tick on a loaded machine can take a while
