"""The MAVLink motion feed and classical-washout motion cueing."""
