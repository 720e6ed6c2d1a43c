# PX4 multirotor: limits of the position controller for OFFBOARD/AUTO setpoints (MPC_*, SI).
horizontal_speed: 2.0   # m/s      (MPC_XY_CRUISE)
climb_speed: 1.0        # m/s      (MPC_Z_VEL_MAX_UP, MPC_Z_V_AUTO_UP)
descent_speed: 0.7      # m/s      (MPC_Z_VEL_MAX_DN, MPC_Z_V_AUTO_DN)
horizontal_accel: 2.0   # m/s^2    (MPC_ACC_HOR)
vertical_accel: 1.5     # m/s^2    (MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX)
jerk: 4.0               # m/s^3    (MPC_JERK_AUTO)
waypoint_radius: 0.5    # m        (NAV_ACC_RAD)
