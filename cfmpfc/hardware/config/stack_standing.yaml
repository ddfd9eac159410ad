# The stack that holds Cassie standing: dispatcher, estimator, the standing controller as
# the tracker, ground-truth footholds. Start the robot first (or add --robot-sim):
#   cfmpfc run robot-sim &
#   cfmpfc run stack --config stack_standing.yaml
lcm_url: memq://            # one supervisor, loops in threads; --lcm-url for a robot network
terrain: flat
processes:
  dispatcher:
    robot_address: 127.0.0.1
    robot_port: 25000
    local_port: 25001
    ground_truth_port: 25002    # robot-sim's side channel; remove on a robot
    watchdog_timeout: 3.0       # s (wall): lockstep robot-sim on a loaded machine (0.5 s fired under load); a robot keeps 0.05
  estimator:
    mode: ground_truth
  osc:
    controller: standing
    gains:                      # cfmpfc.control.standing.StandingSettings
      kp: [1500.0, 500.0, 1500.0, 1500.0, 400.0]
      kd: [20.0, 10.0, 20.0, 20.0, 3.0]
      rate_hz: 2000.0
  perception:
    mode: ground_truth
    rate_hz: 30.0
supervisor:
  restart_limit: 5
  restart_backoff: 0.2
  hang_timeout: 2.0
