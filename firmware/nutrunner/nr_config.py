# Nut-runner tool board configuration (Seeed XIAO RP2040 + W5500 Ethernet module).
# Protocol: docs/protocols/nutrunner.md. Change the network block for your cell.

FW_VERSION = "0.1.0"
PROTOCOL = "1"

# ---- network -------------------------------------------------------------------------------
# None: DHCP. Otherwise (ip, netmask, gateway, dns).
IFCONFIG = ("192.168.10.30", "255.255.255.0", "192.168.10.1", "192.168.10.1")
TCP_HOST = "0.0.0.0"
TCP_PORT = 5030

# ---- pins (XIAO RP2040 pads -> RP2040 GPIO) --------------------------------------------------
# W5500 on SPI0: SCK D8 = GP2, MOSI D10 = GP3, MISO D9 = GP4, CS D7 = GP1, RST D6 = GP0.
SPI_ID = 0
SPI_BAUD = 20_000_000
PIN_SCK = 2
PIN_MOSI = 3
PIN_MISO = 4
PIN_CS = 1
PIN_RST = 0
# Motor driver (BC550B + CSD19534KCS): enable D1 = GP27, PWM D2 = GP28, direction D3 = GP29.
PIN_ENABLE = 27
PIN_PWM = 28
PIN_DIR = 29
DIR_CCW_LEVEL = 1
PWM_FREQ_HZ = 20_000
# W1600 Hall-effect current sensor on A0 = GP26 (ADC0), 3.3 V reference.
PIN_CURRENT = 26
ADC_REF_V = 3.3
SENSOR_ZERO_V = 0.33  # output at 0 A
SENSOR_V_PER_A = 0.05  # sensitivity

# ---- behaviour --------------------------------------------------------------------------------
WATCHDOG_DEFAULT_MS = 500  # host silence before the motor is stopped
WATCHDOG_MIN_MS = 50
WATCHDOG_MAX_MS = 10000
STREAM_DEFAULT_HZ = 500
STREAM_MIN_HZ = 50
STREAM_MAX_HZ = 2000
STALL_CURRENT_A = 45.0  # the tool's stall current at full duty
STALL_FRACTION = 0.8  # stall when i >= STALL_FRACTION * STALL_CURRENT_A * duty ...
STALL_TIME_MS = 250  # ... for this long
HW_WDT_MS = 2000  # RP2040 hardware watchdog: a hung main loop resets the MCU
MAX_LINE = 128
