"""The interface constants: the one definition of every number both sides agree on.

The plant (host, float physics) and the firmware (integer only) meet at the
integer sensor and motor words. Everything that fixes those words -- sensor
counts, word widths, Q formats, genome layout, cycle period, actuator ranges --
is defined here once and imported by ``firmware_model``, ``plant``, ``bus`` and
``ga_host``. Nothing here imports anything of the project.

Q-format table (value = integer / 2**frac_bits unless stated):

==========================  ==========  ===================  =============================
quantity                    C type      integer range        meaning
==========================  ==========  ===================  =============================
ground count                uint16      0..4095 (12 bit)     ADC count, 0 = no return
lateral bit                 uint8       0..1                 obstacle within 3 m
speed word (proprio)        uint16      0..4095 (12 bit)     (v/VMAX+1)/2 * 4095
wheel word (proprio)        uint16      0..4095 (12 bit)     (angle/STEER_MAX+1)/2 * 4095
network input               int32 Q12   0..4096              1.0 = 4096 (bits: 0 or 4096)
weight / bias gene          int16 Q14   -16384..16384        [-1, 1]
threshold gene              int16 Q14   0..16384             [0, 1]
bias input                  const Q12   -4096                the constant -1 neuron
product                     int32 Q26   |p| <= 2**26         input * weight
accumulator                 int32 Q26   |acc| <= 21 * 2**26  < 2**31, cannot overflow
sigmoid LUT input           int32 Q26   clamped [-8, 8]      saturates outside
sigmoid LUT entry / output  uint16 Q15  0..32767             f(x) in [0, 1)
motor word                  uint16 Q15  0..32767             speed / steering command
==========================  ==========  ===================  =============================
"""

from __future__ import annotations

# --- sensors -------------------------------------------------------------
N_GROUND = 12  #: ground IR sensors (Sharp GP2Y0A700-like), 45 deg down from the mast
N_LATERAL = 6  #: lateral IR sensors (Sharp GP2Y3A003-like), binary
N_PROPRIO = 2  #: measured speed, wheel (steering) position
N_INPUTS = N_GROUND + N_LATERAL + N_PROPRIO  #: 20 sensory neurons
N_OUTPUTS = 2  #: motor neurons: speed, steering

ADC_BITS = 12
ADC_MAX = (1 << ADC_BITS) - 1  #: 4095, full-scale count; 0 means "no return"

# --- network fixed point --------------------------------------------------
INPUT_FRAC_BITS = 12  #: network inputs are Q12
INPUT_ONE = 1 << INPUT_FRAC_BITS  #: 4096 == 1.0
WEIGHT_FRAC_BITS = 14  #: genes are int16 Q14
WEIGHT_ONE = 1 << WEIGHT_FRAC_BITS  #: 16384 == 1.0
ACC_FRAC_BITS = INPUT_FRAC_BITS + WEIGHT_FRAC_BITS  #: accumulator Q26
OUT_FRAC_BITS = 15  #: sigmoid output / motor words are Q15
OUT_MAX = (1 << OUT_FRAC_BITS) - 1  #: 32767
#: the safe motor words (SAFE_STOP, and the plant's before a first command): the speed neuron's force level 0
#: (no drive: the plant reads the speed word as a force level, ``plant.actuators``) and the steering word 0.5
#: (16384: straight wheels)
MOTOR_SPEED_STOP = 0
MOTOR_STEER_STRAIGHT = 1 << (OUT_FRAC_BITS - 1)
MOTOR_SAFE = (MOTOR_SPEED_STOP, MOTOR_STEER_STRAIGHT)

INT16_MIN, INT16_MAX = -(1 << 15), (1 << 15) - 1
INT32_MIN, INT32_MAX = -(1 << 31), (1 << 31) - 1

# --- genome ----------------------------------------------------------------
#: gene order: w[speed][0..19], bias[speed], w[steer][0..19], bias[steer], threshold
GENES_PER_NEURON = N_INPUTS + 1
N_WEIGHT_GENES = N_OUTPUTS * GENES_PER_NEURON  #: 42 weights and biases
THRESHOLD_GENE = N_WEIGHT_GENES  #: index 42 (the paper's gene 43)
N_GENES = N_WEIGHT_GENES + 1  #: 43
WEIGHT_RANGE = (-1.0, 1.0)
THRESHOLD_RANGE = (0.0, 1.0)

GENOME_MAGIC = b"RVG1"
GENOME_FORMAT_VERSION = 1

# --- time and actuators (the plant's physical scale of the words) -----------
CYCLE_PERIOD_S = 0.1  #: one sensory-motor cycle (ANN activation)
VMAX_M_S = 0.5  #: speed command at motor word OUT_MAX
STEER_MAX_DEG = 90.0  #: steering command at motor word OUT_MAX (corner wheels)
FITNESS_STEER_ZERO_DEG = 30.0  #: St = 1 - |steer| / 30 deg (paper eq. 2)

# --- ECU -------------------------------------------------------------------
WATCHDOG_CYCLES = 3  #: cycles without a valid sensor set before SAFE_STOP
CYCLE_COUNTER_BITS = 16  #: sensory-motor cycle counter carried on the bus
CYCLE_COUNTER_MOD = 1 << CYCLE_COUNTER_BITS
SOFTWARE_VERSION = "rover-hil-fw 0.1.0"

# --- UDS genome download (ISO 14229 on ISO-TP; CAN ids live in bus/rover.dbc) ---
UDS_DOWNLOAD_ADDRESS = 0x00010000  #: RequestDownload memoryAddress of the staging slot
UDS_SECURITY_LEVEL = 0x01  #: SecurityAccess level: requestSeed 0x01 / sendKey 0x02
UDS_SECURITY_MAX_ATTEMPTS = 3  #: wrong keys before NRC 0x36 (exceededNumberOfAttempts)
UDS_SECURITY_DELAY_S = 10.0  #: lock-out after too many wrong keys: NRC 0x37 until it passes
UDS_S3_TIMEOUT_S = 5.0  #: S3server: a non-default session without requests falls back to default
UDS_TRANSFER_TIMEOUT_S = 5.0  #: a download without TransferData / exit for this long is abandoned
UDS_ROUTINE_ACTIVATE = 0xFF01  #: RoutineControl id: verify the staged image and make it active
#: ReadDataByIdentifier ids (their layouts and values: firmware_model.uds_dids)
DID_ACTIVE_SESSION = 0xF186  #: ISO 14229-1 ActiveDiagnosticSessionDataIdentifier, 1 byte
DID_SOFTWARE_VERSION = 0xF195  #: ASCII SOFTWARE_VERSION
DID_ACTIVE_CRC = 0xF1A0  #: CRC32 of the active genome image, 4 bytes big-endian (0 = none)
DID_ECU_STATE = 0xF1A1  #: EcuState, 1 byte
DID_FAULTS = 0xF1A2  #: fault counters, 1 byte each (FaultCounters field order)
DID_VERIFY_RESULT = 0xF1A3  #: result of the last image verification, 1 byte (0 = none / ok)
#: UDS history since power-on: ECUResets, then requested session changes, uint16 big-endian each (saturating);
#: a bench compares it before and after a run to find resets and session changes it did not make
DID_UDS_HISTORY = 0xF1A4

# --- arena -------------------------------------------------------------------
ARENA_SIZE_M = 60.0
GRID_SQUARES = 20  #: exploration grid is 20 x 20 squares of 3 m
GRID_SQUARE_M = ARENA_SIZE_M / GRID_SQUARES
N_GRID_SQUARES = GRID_SQUARES * GRID_SQUARES  #: 400 exploration squares
