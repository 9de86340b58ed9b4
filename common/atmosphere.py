"""The ISA standard atmosphere below 11 km (ICAO troposphere): what the simulated
barometer measures and what the autopilot reports its readings with."""

from __future__ import annotations

import numpy as np

# ISA troposphere (ICAO standard atmosphere below 11 km).
ISA_SEA_LEVEL_PRESSURE_PA = 101325.0
ISA_SEA_LEVEL_TEMPERATURE_K = 288.15
ISA_LAPSE_RATE_K_PER_M = 0.0065
ISA_EXPONENT = 5.25588  # g0 M / (R L)


def isa_pressure_pa(alt_amsl_m: np.ndarray) -> np.ndarray:
    """Static pressure (Pa) of the ISA troposphere at altitude ``alt_amsl_m`` (m AMSL)."""
    ratio = 1.0 - ISA_LAPSE_RATE_K_PER_M / ISA_SEA_LEVEL_TEMPERATURE_K * np.asarray(alt_amsl_m)
    return ISA_SEA_LEVEL_PRESSURE_PA * ratio**ISA_EXPONENT


def isa_altitude_m(pressure_pa: np.ndarray) -> np.ndarray:
    """Pressure altitude (m AMSL) of a static pressure (Pa), the inverse of ``isa_pressure_pa``."""
    ratio = (np.asarray(pressure_pa) / ISA_SEA_LEVEL_PRESSURE_PA) ** (1.0 / ISA_EXPONENT)
    return ISA_SEA_LEVEL_TEMPERATURE_K / ISA_LAPSE_RATE_K_PER_M * (1.0 - ratio)


def isa_temperature_c(alt_amsl_m: np.ndarray) -> np.ndarray:
    """Air temperature (deg C) of the ISA troposphere at ``alt_amsl_m`` (m AMSL)."""
    kelvin = ISA_SEA_LEVEL_TEMPERATURE_K - ISA_LAPSE_RATE_K_PER_M * np.asarray(alt_amsl_m)
    return kelvin - 273.15
