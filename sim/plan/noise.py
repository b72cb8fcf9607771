"""The sensors and noise a plan assumes (:class:`PlanNoise`), as the simulator and the bound
take them."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from calib.errors import InputError
from calib.estimate import EstimationOptions, NoiseModel
from sim.plan.limits import check_range, check_reference
from sim.sensors import (
    EncoderSettings,
    GyroSettings,
    MocapSettings,
    SensorSettings,
)


# --------------------------------------------------------------------------- noise
@dataclass(frozen=True)
class PlanNoise:
    """The scenario the bound is computed for (standard deviations).

    Attributes
    ----------
    slip_sigma : float
        Relative white wheel slip per 1 ms (the estimator's noise model).
    mocap_sigma_pos_m, mocap_sigma_yaw_deg : float
        Mocap noise per sample (reference ``mocap``).
    fix_sigma_pos_m, fix_sigma_yaw_deg : float
        Noise of a hand-measured pose fix (reference ``fixes``).
    encoder_rate_hz, mocap_rate_hz : float
        Sample rates of the logs.
    gyro_sigma_radps : float or None
        White noise of a yaw-rate gyro sample, rad/s; None: no gyro. A gyro goes with the
        reference ``fixes`` only (it ties the heading between the fixes, as ``omnical
        calibrate --reference fixes --gyro`` uses it); its scale error, delay and a bias per run are
        estimated with the calibration, so the bound carries them as nuisance parameters.
    gyro_rate_hz : float
        Sample rate of the gyro, Hz (used only with ``gyro_sigma_radps``).
    wheel_walk : float
        Additive wheel-angle random walk, rad/sqrt(s) (the estimator's noise model; 0: none).

    Raises
    ------
    InputError
        For a noise or rate that is not positive and finite (slip: not >= 0).
    """

    slip_sigma: float = 0.01
    mocap_sigma_pos_m: float = 0.5e-3
    mocap_sigma_yaw_deg: float = 0.1
    fix_sigma_pos_m: float = 2e-3
    fix_sigma_yaw_deg: float = 0.5
    encoder_rate_hz: float = 100.0
    mocap_rate_hz: float = 100.0
    gyro_sigma_radps: float | None = None
    gyro_rate_hz: float = 200.0
    wheel_walk: float = 0.0

    def __post_init__(self) -> None:
        keys = ["mocap_sigma_pos_m", "mocap_sigma_yaw_deg", "fix_sigma_pos_m",
                "fix_sigma_yaw_deg", "encoder_rate_hz", "mocap_rate_hz", "gyro_rate_hz"]
        if self.gyro_sigma_radps is not None:
            keys.append("gyro_sigma_radps")
        for key in keys:
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"{key} must be positive and finite, got {v!r}")
            check_range(key, v)
        for key in ("slip_sigma", "wheel_walk"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"{key} must be >= 0, got {v!r}")
            check_range(key, v)

    @property
    def gyro(self) -> bool:
        """Whether the scenario has a yaw-rate gyro."""
        return self.gyro_sigma_radps is not None

    def without_gyro(self) -> PlanNoise:
        """The same scenario without the gyro."""
        return replace(self, gyro_sigma_radps=None)

    def options(self, reference: str) -> EstimationOptions:
        """Estimation options of the shared model for ``reference``.

        The estimator has one ground-truth noise for all poses, so for fixes its mocap fields
        carry the fix noise. With a gyro (fixes only) the options use it
        (``EstimationOptions.gyro``, knots at its default ``gyro_step_s``) at this noise.

        Raises
        ------
        InputError
            For an unknown reference, or a gyro with the reference ``mocap``.
        """
        check_reference(reference)
        check_gyro(reference, self)
        if reference == "mocap":
            nm = NoiseModel(self.mocap_sigma_pos_m, self.mocap_sigma_yaw_deg, self.slip_sigma,
                            wheel_walk=self.wheel_walk)
            return EstimationOptions(model="shared", noise=nm)
        nm = NoiseModel(self.fix_sigma_pos_m, self.fix_sigma_yaw_deg, self.slip_sigma,
                        wheel_walk=self.wheel_walk)
        if self.gyro_sigma_radps is None:
            return EstimationOptions(model="shared", noise=nm)
        return EstimationOptions(model="shared", gyro=True,
                                 noise=replace(nm, gyro_sigma_radps=self.gyro_sigma_radps))

    def sensors(self, reference: str, noisy: bool) -> SensorSettings:
        """Simulator sensor settings (noise-free for the bound, else at this noise).

        With a gyro it is sampled at ``gyro_rate_hz``, without bias (noise-free: no white
        noise either).
        """
        check_reference(reference)
        pos, yaw = ((self.mocap_sigma_pos_m, self.mocap_sigma_yaw_deg) if reference == "mocap"
                    else (self.fix_sigma_pos_m, self.fix_sigma_yaw_deg))
        if not noisy:
            pos, yaw = 0.0, 0.0
        gyro = None
        if self.gyro_sigma_radps is not None:
            gyro = GyroSettings(rate_hz=self.gyro_rate_hz,
                                sigma_radps=self.gyro_sigma_radps if noisy else 0.0,
                                bias_radps=0.0)
        return SensorSettings(encoder=EncoderSettings(rate_hz=self.encoder_rate_hz),
                              mocap=MocapSettings(rate_hz=self.mocap_rate_hz, sigma_pos_m=pos,
                                                  sigma_yaw_deg=yaw), gyro=gyro)


def check_gyro(reference: str, noise: PlanNoise) -> None:
    """Raise :class:`InputError` if ``noise`` has a gyro and ``reference`` is not ``fixes``."""
    if noise.gyro and reference != "fixes":
        raise InputError("--gyro is used between pose fixes (--reference fixes): motion "
                         "capture measures the heading already")


