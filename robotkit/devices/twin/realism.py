"""How far the twin departs from ideal sensing and timing (the sim-to-real knobs)."""

from __future__ import annotations

from dataclasses import dataclass, replace


@dataclass(frozen=True)
class TwinRealism:
    """Sensor and timing imperfections of the twin. Defaults model the paper's hardware."""

    encoder_counts: int = 1024
    """Pendulum encoder resolution in counts per revolution (the board's 10-bit encoder)."""
    arm_counts: int = 4096
    """ADC counts over the servo's full travel (12-bit ADC on the feedback potentiometer)."""
    encoder_noise_counts: float = 0.5
    """Standard deviation of the encoder reading's noise, in counts."""
    arm_noise_counts: float = 2.0
    """Standard deviation of the arm reading's noise, in ADC counts."""
    imu_noise_rad: float = 0.005
    """Quadruped: standard deviation of yaw, pitch and roll noise, in rad."""
    imu_drift_rad_s: float = 0.0005
    """Quadruped: yaw drift rate of the IMU's heading, in rad/s (random sign per episode)."""
    action_latency_s: float = 0.010
    """Time from the host sending an action to the servo receiving it (WiFi + MQTT)."""
    action_jitter_s: float = 0.005
    """Half-width of the uniform jitter added to the action latency."""
    observation_delay_s: float = 0.0
    """How long before the end of a control period the reported sensors were sampled."""

    def __post_init__(self) -> None:
        if self.encoder_counts < 16 or self.arm_counts < 16:
            raise ValueError("encoder and arm resolution must be at least 16 counts")
        for name in (
            "encoder_noise_counts",
            "arm_noise_counts",
            "imu_noise_rad",
            "imu_drift_rad_s",
            "action_latency_s",
            "action_jitter_s",
            "observation_delay_s",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must not be negative, got {getattr(self, name)}")

    @classmethod
    def ideal(cls) -> TwinRealism:
        """Exact sensing, no latency: the twin as a textbook simulator."""
        return cls(
            encoder_counts=1 << 24,
            arm_counts=1 << 24,
            encoder_noise_counts=0.0,
            arm_noise_counts=0.0,
            imu_noise_rad=0.0,
            imu_drift_rad_s=0.0,
            action_latency_s=0.0,
            action_jitter_s=0.0,
            observation_delay_s=0.0,
        )

    def with_changes(self, **changes: float) -> TwinRealism:
        return replace(self, **changes)  # type: ignore[arg-type]
