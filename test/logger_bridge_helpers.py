"""What the logger_bridge tests share: driving the node through its lifecycle services (what
`ros2 lifecycle set/get` call), a subscriber that keeps everything, and the status as a dict."""
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.qos import QoSProfile, ReliabilityPolicy

from racecar_sim_ros.logs import topics
from racecar_sim_ros.nodes.infra.qos import qos_for

NS = "/racecar"
BRIDGE = f"{NS}/logger_bridge"
DEEP = QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE)
TRANSITIONS = {"configure": Transition.TRANSITION_CONFIGURE, "activate": Transition.TRANSITION_ACTIVATE,
               "deactivate": Transition.TRANSITION_DEACTIVATE, "cleanup": Transition.TRANSITION_CLEANUP,
               "shutdown": Transition.TRANSITION_UNCONFIGURED_SHUTDOWN}


class Lifecycle:
    """ChangeState / GetState clients of the bridge, as `ros2 lifecycle set <node> <label>` uses them."""

    def __init__(self, graph, probe, node=BRIDGE):
        self.graph = graph
        self.change = probe.create_client(ChangeState, f"{node}/change_state")
        self.get = probe.create_client(GetState, f"{node}/get_state")

    def set(self, label: str, by_id: bool = False) -> bool:
        req = ChangeState.Request()
        if by_id:
            req.transition.id = TRANSITIONS[label]
        else:
            req.transition.label = label
        return self.graph.call(self.change, req).success

    def state(self) -> str:
        return self.graph.call(self.get, GetState.Request()).current_state.label


def status_values(arr) -> dict:
    """The key/values of a bridge status (DiagnosticArray) as strings, plus level and message."""
    st = arr.status[0]
    return {**{kv.key: kv.value for kv in st.values}, "_level": int.from_bytes(st.level, "little")
            if isinstance(st.level, bytes) else int(st.level), "_message": st.message}


def collect(probe, msg_type, topic, qos=DEEP):
    """A list that fills with every message on ``topic``."""
    got = []
    probe.create_subscription(msg_type, topic, got.append, qos)
    return got


def collect_status(probe):
    from diagnostic_msgs.msg import DiagnosticArray

    return collect(probe, DiagnosticArray, f"{NS}/{topics.BRIDGE_STATUS.name}", qos_for(topics.BRIDGE_STATUS))


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
