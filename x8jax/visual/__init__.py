"""Seeing a flight, off the compiled path: `flight` records what a replay needs while an episode
is flown, `render` turns the record into frames and videos, `flightgear` streams it to
FlightGear as native-FDM packets."""
