# ArduPilot Copter (GUIDED velocity targets): position_outdoor
# Outdoor flight (GPS): clamped to <=1.5 m/s horizontally, integral for wind.
# Per-axis PID from position error (m, rad) to velocity command (m/s, rad/s).
# integral_limit bounds the integral contribution (output units).

x:  # output in m/s along body forward
  kp: 1.0
  ki: 0.08
  kd: 0.1
  output_min: -1.5
  output_max: 1.5
  integral_limit: 0.5
  derivative_filter_tau: 0.05

y:  # output in m/s along body left
  kp: 1.0
  ki: 0.08
  kd: 0.1
  output_min: -1.5
  output_max: 1.5
  integral_limit: 0.5
  derivative_filter_tau: 0.05

z:  # output in m/s (up)
  kp: 1.0
  ki: 0.05
  kd: 0.0
  output_min: -1.0
  output_max: 1.0
  integral_limit: 0.3

yaw:  # output in rad/s
  kp: 1.5
  ki: 0.0
  kd: 0.0
  output_min: -1.0
  output_max: 1.0
