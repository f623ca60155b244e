"""What `uuv run` and the two processes it starts agree on besides MAVLink: the environment
variables that hand things over (a signing key, the bridge's socket, progress, write failures) and
the line each process announces once its link is open.

Plain constants in a module of their own, so the launcher starts both processes without loading
the link's code (pymavlink, the MCAP writer): tens of ms of every run's start-up.
"""

KEY_FD_ENV = "UUV_SIGNING_KEY_FD"  # the inherited pipe the run's fresh signing key is on
LISTEN_FD_ENV = "UUV_LISTEN_FD"  # the bridge's UDP socket, bound by `uuv run` (`link.take_handed_socket`)
PROGRESS_ENV = "UUV_PROGRESS"  # names the process that shows progress on stderr (a terminal's)
REPORT_ENV = "UUV_REPORT_WRITE_FAILURES"  # say write failures to `uuv run`, not to the user
WRITE_FAILURE = "uuv write failure: "  # that report: one stdout line, then a JSON object

LISTENING = "uuv bridge: listening on"  # + the bridge's URL
CONNECTED = "uuv controller: talking from"  # + the controller's URL
