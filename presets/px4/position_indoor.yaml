# PX4 multirotor (OFFBOARD velocity setpoints): position_indoor
# Indoor flight (vision pose): gentle, clamped to <=0.8 m/s horizontally.
# Per-axis PID from position error (m, rad) to velocity command (m/s, rad/s).
# integral_limit bounds the integral contribution (output units).

x:  # output in m/s along body forward
  kp: 0.9
  ki: 0.05
  kd: 0.05
  output_min: -0.8
  output_max: 0.8
  integral_limit: 0.3
  derivative_filter_tau: 0.05

y:  # output in m/s along body left
  kp: 0.9
  ki: 0.05
  kd: 0.05
  output_min: -0.8
  output_max: 0.8
  integral_limit: 0.3
  derivative_filter_tau: 0.05

z:  # output in m/s (up)
  kp: 0.9
  ki: 0.05
  kd: 0.0
  output_min: -0.5
  output_max: 0.5
  integral_limit: 0.2

yaw:  # output in rad/s
  kp: 1.5
  ki: 0.0
  kd: 0.0
  output_min: -0.8
  output_max: 0.8
