"""Find the target in a log's measured points (`hfrecon target`, `process --detect-target`)."""

from hfrecon.target_detect.fit import Detection, detect_target
from hfrecon.target_detect.log_points import detect_in_log, log_points

__all__ = ["Detection", "detect_in_log", "detect_target", "log_points"]
