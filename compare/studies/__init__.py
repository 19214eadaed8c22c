"""What a user asks for, one module a study: the paper, comparisons of logs (with sliding outage windows and
EKF-against-smoother tables), calibration selection and bound, tune, soak, bench and sweeps. Each is a
function a user can call from Python and returns a typed result; the CLI only parses and prints."""
