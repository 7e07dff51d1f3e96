# The board's hardware: the motor driver outputs, the current sensor and the W5500.
import machine
import network
import nr_config as cfg


class Motor:
    """Enable line, PWM and direction into the NPN/MOSFET driver. Off at construction."""

    def __init__(self):
        self.enable = machine.Pin(cfg.PIN_ENABLE, machine.Pin.OUT, value=0)
        self.direction = machine.Pin(cfg.PIN_DIR, machine.Pin.OUT, value=0)
        self.pwm = machine.PWM(machine.Pin(cfg.PIN_PWM))
        self.pwm.freq(cfg.PWM_FREQ_HZ)
        self.pwm.duty_u16(0)

    def set(self, run, loosen, duty):
        if not run:
            # order matters: cut the enable line first, then the PWM
            self.enable.value(0)
            self.pwm.duty_u16(0)
            return
        self.direction.value(cfg.DIR_CCW_LEVEL if loosen else 1 - cfg.DIR_CCW_LEVEL)
        self.pwm.duty_u16(int(max(0.0, min(1.0, duty)) * 65535))
        self.enable.value(1)


class CurrentSensor:
    """The W1600 Hall sensor on an ADC pin, in amperes (>= 0)."""

    def __init__(self):
        self.adc = machine.ADC(machine.Pin(cfg.PIN_CURRENT))

    def read_a(self):
        volts = self.adc.read_u16() * cfg.ADC_REF_V / 65535
        amps = (volts - cfg.SENSOR_ZERO_V) / cfg.SENSOR_V_PER_A
        return amps if amps > 0 else 0.0


def start_network():
    """Bring the W5500 up; returns the NIC."""
    spi = machine.SPI(
        cfg.SPI_ID,
        baudrate=cfg.SPI_BAUD,
        sck=machine.Pin(cfg.PIN_SCK),
        mosi=machine.Pin(cfg.PIN_MOSI),
        miso=machine.Pin(cfg.PIN_MISO),
    )
    nic = network.WIZNET5K(spi, machine.Pin(cfg.PIN_CS), machine.Pin(cfg.PIN_RST))
    nic.active(True)
    nic.ifconfig("dhcp" if cfg.IFCONFIG is None else cfg.IFCONFIG)
    return nic
