"""Column layout of the kernel's arrays: parameter rows, state rows, outputs, observations.

The physics (:mod:`regen_env.components`, :mod:`regen_env.integrator`) and the interval
driver (:mod:`regen_env.kernel`) index flat float64 rows by these names; the shapes of the
arrays are in :mod:`regen_env.kernel`. Parameter rows are written by
:mod:`regen_env.model` only.
"""

from __future__ import annotations

# --- parameter row columns --------------------------------------------------------------
P_MASS = 0
P_LF = 1
P_LR = 2
P_H = 3
P_IZ = 4
P_RW = 5
P_JAXLE = 6
P_KAERO = 7
P_FROLL = 8
P_G = 9
P_CXF = 10
P_CXR = 11
P_CAF = 12
P_CAR = 13
P_F_TPEAK = 14
P_F_PMAX = 15
P_F_WMAX = 16
P_F_GEAR = 17
P_R_TPEAK = 18
P_R_PMAX = 19
P_R_WMAX = 20
P_R_GEAR = 21
P_RCHG = 22
P_QAS = 23
P_IMAX = 24
P_MU = 25
P_GRADE = 26
P_DT_CTRL = 27
P_DT_SUB = 28
P_V_STOP = 29
P_V_FLOOR = 30
P_NLEV = 31
P_TLEV = 32
P_DMAX = 33
P_NPTS = 34
P_FMAP_NS = 35
P_FMAP_NT = 36
P_FMAP_OFF = 37
P_RMAP_NS = 38
P_RMAP_NT = 39
P_RMAP_OFF = 40
P_SOC_N = 41
P_SOC_OFF = 42
P_COS_GRADE = 43
P_SIN_GRADE = 44
P_ABS_USE = 45
P_MU_VARIES = 46  # 1.0: mu follows the profile's row 3 (set per substep); 0.0: constant P_MU
P_MU_MAX = 47  # the largest mu of the profile (the stop check's deceleration bound)
N_PARAM = 48

# --- state columns (SI units; ledger in J) ----------------------------------------------
S_VX = 0
S_VY = 1
S_R = 2
S_WF = 3
S_WR = 4
S_SOC = 5
S_X = 6
S_Y = 7
S_PSI = 8
S_T = 9
S_AX = 10
S_KE0 = 11
S_DONE = 12
L_BATT = 13
L_BATT_LOSS = 14
L_MLOSS_F = 15
L_MLOSS_R = 16
L_FRIC_F = 17
L_FRIC_R = 18
L_AERO = 19
L_ROLL = 20
L_SLIP_F = 21
L_SLIP_R = 22
L_POT = 23
L_CAP = 24
N_STATE = 25

SINK_COLUMNS = ((L_BATT, -1), (L_BATT_LOSS, -1), (L_MLOSS_F, L_MLOSS_R), (L_FRIC_F, L_FRIC_R),
                (L_AERO, -1), (L_ROLL, -1), (L_SLIP_F, L_SLIP_R))
"""State columns of the top-level sinks in LEDGER_KEYS order: (column, its pair or -1);
a sink with a pair is front plus rear."""
DETAIL_COLUMNS = (L_MLOSS_F, L_MLOSS_R, L_FRIC_F, L_FRIC_R, L_CAP, L_SLIP_F, L_SLIP_R)
"""State columns of the detail entries, in LEDGER_DETAIL_KEYS order (the closure error
last, computed)."""

# --- per-interval outputs ---------------------------------------------------------------
O_BATT = 0
O_TEM_F = 1
O_TFR_F = 2
O_TEM_R = 3
O_TFR_R = 4
O_BETA = 5
O_TTOT = 6
O_CUT = 7
O_STOPPED = 8
O_TRUNC = 9
O_DT = 10
O_APPLIED = 11
"""Interval-mean brake torque applied at the wheels, EM and friction of both axles [N m]."""
O_DEMAND_MET = 12
"""Applied over demanded brake torque (interval means), in [0, 1]; 1 without demand."""
O_ABS = 13
"""Fraction of the interval with the ABS releasing brake torque on an axle, in [0, 1]."""
O_SPEED = 14
"""Planar speed of the centre of gravity at the end of the interval [m/s]."""
O_EMF_PEAK = 15
"""Largest front EM torque the allocator gave in any substep evaluated in the interval,
before the charging cap [N m]: every level whose command torque is at least this one
follows the same physics from the same state (:meth:`dp_expert.dp.DPSolver.stage_rewards`
skips their cells)."""
O_LEDGER = 16
"""First of the N_LEDGER ledger columns (kJ, cumulative), in LEDGER_KEYS order."""
N_LEDGER = 17
N_OUT = O_LEDGER + N_LEDGER

LEDGER_KEYS = ("kinetic_kj", "potential_kj", "battery_kj", "battery_loss_kj", "motor_loss_kj",
               "friction_kj", "aero_kj", "rolling_kj", "tire_slip_kj")
"""Top-level ledger entries: the energy given up by the car, then the sinks."""
LEDGER_DETAIL_KEYS = ("motor_loss_front_kj", "motor_loss_rear_kj", "friction_front_kj",
                      "friction_rear_kj", "friction_from_charge_limit_kj",
                      "tire_slip_front_kj", "tire_slip_rear_kj", "closure_error_kj")
"""Finer breakdown, in the ledger's nested ``detail`` dict."""
LG_KINETIC = 0
"""Ledger index of the kinetic energy given up (LEDGER_KEYS order)."""
LG_POTENTIAL = 1
"""Ledger index of the potential energy given up."""
LG_SINKS = 2
"""Ledger index of the first top-level sink (LEDGER_KEYS[2:])."""
LG_DETAIL = LG_SINKS + 7
"""Ledger index of the first detail entry (LEDGER_DETAIL_KEYS)."""
LG_CLOSURE = N_LEDGER - 1
"""Ledger index of the closure error (the last detail entry)."""

# --- observation columns ----------------------------------------------------------------
OBS_V = 0
OBS_PEDAL = 1
OBS_PEDAL_RATE = 2
OBS_DEMAND = 3
OBS_Z = 4
OBS_LEVEL = 5
OBS_T = 6
OBS_MU = 7
OBS_SLIP_F = 8
OBS_SLIP_R = 9
OBS_SOC = 10
OBS_GRADE = 11
OBS_LIM_F = 12
OBS_LIM_R = 13
N_OBS = 14

V_MAX_OBS = 100.0
"""Upper bound of the speed observation [m/s]; the observation is clipped there (a valid
profile starts below 60 m/s and a braking car does not reach it)."""

SLIP_MIN = -0.99
"""Slip is clamped to [SLIP_MIN, SLIP_MAX]: away from -1 (locked wheel) where Dugoff's
1/(1 + sigma) blows up."""
SLIP_MAX = 1.0



# --- substep trace columns ----------------------------------------------------------------
T_TIME = 0
"""Mid-point time of the substep [s]."""
T_DT = 1
"""Substep length [s]."""
T_Z = 2
"""Braking intensity the driver demands, eq. 1 [g]."""
T_Z_APPLIED = 3
"""Braking intensity the allocator applies: the demand, or the road's limit [g]."""
T_BETA_LO = 4
"""Lower edge of the ECE R13-H band at the applied intensity [-]."""
T_BETA_HI = 5
"""Upper edge of the band [-]."""
T_BETA = 6
"""Front share of the brake torque applied at the wheels [-] (0 without braking)."""
T_TEM_F = 7
T_TFR_F = 8
T_TEM_R = 9
T_TFR_R = 10
"""Front/rear EM and friction torque applied at the wheels [N m]."""
T_DEMAND = 11
"""Driver's demanded brake torque, eq. 2 [N m]."""
T_SPEED = 12
"""Planar speed at the end of the substep [m/s]."""
T_SLIP_F = 13
T_SLIP_R = 14
"""Longitudinal slip of the front/rear wheel at the end of the substep [-]."""
T_ABS = 15
"""1 where the ABS released brake torque on an axle in this substep, else 0."""
N_TRACE = 16
