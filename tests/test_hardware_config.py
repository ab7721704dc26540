"""HardwareConfig validation and the HardwareStatus vector (vfi_drake.robot.hardware.config):
no pypot needed."""

from __future__ import annotations

import pytest

from vfi_drake.core.config import ConfigError, from_dict
from vfi_drake.robot.hardware.config import HardwareConfig, HardwareStatus


def test_config_validation_names_field_and_value():
    cfg = HardwareConfig()
    assert (cfg.control_rate_hz, cfg.watchdog_timeout_s, cfg.on_watchdog, cfg.max_speed_rad_s) == (50.0, 0.2, "hold", 1.0)
    for kw, field, shown in [
        ({"control_rate_hz": 0.0}, "control_rate_hz", "0.0"),
        ({"control_rate_hz": float("nan")}, "control_rate_hz", "nan"),
        ({"watchdog_timeout_s": -1.0}, "watchdog_timeout_s", "-1.0"),
        ({"on_watchdog": "explode"}, "on_watchdog", "'explode'"),
        ({"on_shutdown": "limp"}, "on_shutdown", "'limp'"),
        ({"max_speed_rad_s": 0.0}, "max_speed_rad_s", "0.0"),
        ({"max_speed_rad_s": (1.0, -1.0)}, r"max_speed_rad_s\[1\]", "-1.0"),
        ({"limit_margin_rad": -0.1}, "limit_margin_rad", "-0.1"),
        ({"velocity_source": "psychic"}, "velocity_source", "'psychic'"),
        ({"serial_port": ""}, "serial_port", "''"),
        ({"deadline_factor": 1.0}, "deadline_factor", "1.0"),
        ({"sync_read": "maybe"}, "sync_read", "'maybe'"),
        ({"sync_read": 1}, "sync_read", "1"),
        ({"on_stale": "panic"}, "on_stale", "'panic'"),
        ({"stale_after_periods": 1.0}, "stale_after_periods", "1.0"),
        ({"bus_lost_after_s": 0.0}, "bus_lost_after_s", "0.0"),
        ({"fresh_timeout_s": -1.0}, "fresh_timeout_s", "-1.0"),
        ({"startup_bus_timeout_s": 0.0}, "startup_bus_timeout_s", "0.0"),
        ({"shutdown_retries": 0}, "shutdown_retries", "0"),
        ({"baudrate": 0}, "baudrate", "0"),
        ({"bus_process": "yes"}, "bus_process", "'yes'"),
    ]:
        with pytest.raises(ConfigError, match=field) as e:
            HardwareConfig(**kw)
        assert f"= {shown}:" in str(e.value), str(e.value)
    with pytest.raises(ConfigError, match="max_speed_rad_s"):
        HardwareConfig(max_speed_rad_s=(1.0, 2.0)).max_speed_vector(15)
    # The bus defaults: SYNC_READ detected at connect, the bus in its own process, a reading
    # stale after 4 periods (80 ms at 50 Hz), the run lost after 1 s of stale readings.
    assert (cfg.sync_read, cfg.bus_process, cfg.on_stale, cfg.bus_lost_after_s) == ("auto", True, "hold", 1.0)
    assert cfg.stale_after_s == pytest.approx(0.08)
    # Loads strictly from plain dicts (YAML) through vfi_drake.core.config.
    cfg = from_dict(HardwareConfig, {"control_rate_hz": 25, "on_watchdog": "compliant", "dry_run": True})
    assert cfg.period_s == pytest.approx(0.04) and cfg.on_watchdog == "compliant"
    with pytest.raises(ConfigError, match="watchdog_timout"):
        from_dict(HardwareConfig, {"watchdog_timout_s": 1.0})


def test_status_vector_roundtrip():
    s = HardwareStatus(nan_commands=1, clamped=2, watchdog_trips=3, missed_deadlines=4, bus_errors=5,
                       watchdog_active=True, bus_ok=False)
    assert s.to_vector().shape == (HardwareStatus.SIZE,)
    assert HardwareStatus.from_vector(s.to_vector()) == s
