"""ropetwin core: data, perception, simulation and policies. Never imports `app`."""
