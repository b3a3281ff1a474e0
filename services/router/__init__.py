"""The bus router: a zenoh session in router mode (no zenohd binary installs here)."""
