# ArduPilot Copter: limits the FCU applies to position setpoints (GUIDED, AC_WPNav).
# SI units here; to_fcu_params() writes WP_SPD/WP_SPD_UP/WP_SPD_DN/WP_ACC/WP_ACC_Z/WP_JERK/
# WP_RADIUS_M (4.7+, m/s, m/s^2, m) or the legacy cm/s WPNAV_* names, whichever the vehicle has.
horizontal_speed: 2.0   # m/s      (WP_SPD / WPNAV_SPEED)
climb_speed: 1.0        # m/s      (WP_SPD_UP / WPNAV_SPEED_UP)
descent_speed: 0.7      # m/s      (WP_SPD_DN / WPNAV_SPEED_DN)
horizontal_accel: 1.0   # m/s^2    (WP_ACC / WPNAV_ACCEL)
vertical_accel: 0.8     # m/s^2    (WP_ACC_Z / WPNAV_ACCEL_Z)
jerk: 1.0               # m/s^3    (WP_JERK / WPNAV_JERK)
waypoint_radius: 0.5    # m        (WP_RADIUS_M / WPNAV_RADIUS)
