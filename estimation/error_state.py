"""The error state of the navigation filter: its 17 components and where each one sits.

One definition for the filter (:mod:`wievle_ocp.estimation.ekf`, whose module docstring defines each
error) and for the sensors' measurement Jacobians (:mod:`wievle_ocp.estimation.sensors`)::

    dp (0:3)  dv (3:6)  dth (6:9)  dba (9:12)  dbg (12:15)  dbd (15)  dbc (16)

NED position [m], velocity [m/s], tilt and heading [rad], accelerometer [m/s^2] and gyro
[rad/s] bias errors in {E}, depth-sensor offset [m] and compass bias [rad].
"""

N_ERROR = 17
P_, V_, TH_, BA_, BG_ = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
BD_, BC_ = 15, 16
