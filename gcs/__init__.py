"""The station: CLI, flight-text runner, MAVLink mission client, dashboard, reports."""
