/*
 * txrobot: the single source of the domain types shared by the services and
 * the robot nodes (thesis, chapter 3.2).
 *
 * Conventions
 *  - Fields named `*_json` / documented as JSON carry a JSON document as text,
 *    so any language can read them without a schema of its own. The Python
 *    side exposes them as parsed values (see txrobot.shared.models).
 *  - Identifiers are short printable strings: [A-Za-z0-9_.:-], 1..128 chars.
 *  - Times are seconds (double) on the server's clock.
 */
namespace py txrobot
namespace rs txrobot
namespace cpp txrobot

/* A resource may have one holder (EXCLUSIVE) or any number (SHARED). */
enum Sharing {
  EXCLUSIVE = 1,
  SHARED = 2,
}

/* ONLINE while heartbeats arrive; OFFLINE after the heartbeat timeout. */
enum ResourceState {
  ONLINE = 1,
  OFFLINE = 2,
}

/* Figure 3.1: queued -> running -> finished | aborted; queued -> removed. */
enum TransactionState {
  QUEUED = 1,
  RUNNING = 2,
  FINISHED = 3,
  ABORTED = 4,
  REMOVED = 5,
}

/* How often a trigger fires before it is removed (figure 3.3). */
enum TriggerMode {
  ONCE = 1,
  REPEAT = 2,
  PERMANENT = 3,
}

enum TaskStatus {
  SUCCEEDED = 1,
  FAILED = 2,
  CANCELLED = 3,
}

/* The smallest unit used to create a behaviour (thesis 3.2.1). */
struct Resource {
  1: required string id,
  /* The robot group: resources of one robot share it. */
  2: required string robot,
  /* e.g. LoomoBase, LoomoVoice, LoomoHead, LoomoDisplay, LoomoSensors */
  3: required string kind,
  4: required Sharing sharing,
  5: ResourceState state = ResourceState.OFFLINE,
  /* Lease holders (at most one for an EXCLUSIVE resource). */
  6: list<string> holders = [],
  /* Fencing token of the newest lease on this resource; 0 = never leased. */
  7: i64 epoch = 0,
  /* Server time of the last heartbeat. */
  8: double last_heartbeat = 0.0,
}

/* A lease of one resource. `epoch` grows with every lease of the resource;
 * a robot node refuses commands that carry an epoch older than the newest it
 * has seen for that resource (fencing). */
struct Lease {
  1: required string resource_id,
  2: required string holder,
  3: required i64 epoch,
  4: required i32 priority,
}

/* One executable action. `resources` lists the resource kinds it needs;
 * the server fills it from its task table. */
struct Task {
  1: required string kind,
  /* JSON object with the task's arguments. */
  2: string parameters_json = "{}",
  3: list<string> resources = [],
}

/* Tasks of one list run in sequence. */
struct TaskList {
  1: required list<Task> tasks,
}

/* Task lists of one transaction run concurrently (thesis 3.2.1). */
struct Transaction {
  1: string id = "",
  /* 0 (lowest) .. 100 (highest); emergency stops rank above every priority. */
  2: i32 priority = 0,
  3: required list<TaskList> task_lists,
  /* Attribute name -> JSON argument; an attribute names a weight function
   * (e.g. path_length) that breaks ties between resource choices. */
  4: map<string, string> attributes = {},
  5: TransactionState state = TransactionState.QUEUED,
  /* Free text to find a transaction again (triggers filter on it). */
  6: string label = "",
  /* Why it ended, when it did not finish. */
  7: string reason = "",
  /* Resource ids leased while running. */
  8: list<string> leased = [],
  9: double created_at = 0.0,
  10: double ended_at = 0.0,
}

/* Reacts to events of `event_type` (a topic pattern; `*` one segment,
 * `**` any rest) whose payload matches `filter_json` (a JSON object: each key
 * a dotted path into the payload, each value the value it must equal, or a
 * list of values it must be one of). Firing registers `transaction`, in which
 * any string parameter "$event.PATH" is replaced by that payload value. */
struct Trigger {
  1: string id = "",
  2: required string event_type,
  3: string filter_json = "{}",
  4: TriggerMode mode = TriggerMode.ONCE,
  /* Firings left when mode is REPEAT. */
  5: i32 remaining = 1,
  6: optional Transaction transaction,
  /* Do not fire while the transaction of the previous firing is still
   * queued or running. */
  7: bool skip_while_active = false,
  8: string label = "",
  9: i32 fired = 0,
}

/* Everything on the bus. `type` is the topic, e.g. resource.offline. */
struct Event {
  1: required string type,
  /* JSON object. */
  2: string payload_json = "{}",
  3: string source = "",
  /* Monotonic per bus. */
  4: i64 seq = 0,
  5: double timestamp = 0.0,
  /* Topic a reply goes to (request/reply); empty for plain events. */
  6: string reply_to = "",
}

/* A robot's pose in the map frame: centimetres and degrees (thesis 5.2.1). */
struct RobotPose {
  1: required string robot,
  2: double x_cm = 0.0,
  3: double y_cm = 0.0,
  4: double theta_deg = 0.0,
  5: double timestamp = 0.0,
}

/* A robot as the API shows it: its resources and last pose. */
struct Robot {
  1: required string id,
  /* True while every resource of the robot is online. */
  2: bool online = false,
  3: list<Resource> resources = [],
  4: optional RobotPose pose,
}

/* A task's outcome as reported by the robot node. */
struct TaskResult {
  1: required string run_id,
  2: required TaskStatus status,
  3: string reason = "",
  /* JSON object with task-specific results (e.g. the user's response). */
  4: string output_json = "{}",
}

/* ------------------------------------------------------------------------
 * The robot-node protocol (docs/robot-protocol.md).
 *
 * A robot node is a Thrift server of RobotNode (it receives commands) and a
 * client of RobotGateway (it registers, beats and reports). Both use the
 * binary protocol over buffered TCP transport.
 * ---------------------------------------------------------------------- */

/* Why a gateway call was refused; nothing was changed. */
exception ProtocolError {
  /* e.g. InvalidArgument, UnknownRobot, UnknownResourceKind */
  1: string kind,
  2: string message,
}

/* A node's answer to startTask. */
struct StartReply {
  1: required bool accepted,
  2: string reason = "",
}

/* Calls a robot node makes on the gateway. */
service RobotGateway {
  /* Register (or re-register) `robot` with its resources; the node's own
   * RobotNode server listens at callback_host:callback_port. Returns the
   * resources as registered, with their current epochs. Counts as a heartbeat. */
  list<Resource> registerRobot(1: string robot, 2: list<Resource> resources,
                               3: string callback_host, 4: i32 callback_port)
    throws (1: ProtocolError error),
  /* Keep the robot's resources online; send more often than the heartbeat
   * timeout (the parameter heartbeat.timeout, 3 s by default). */
  void heartbeat(1: string robot) throws (1: ProtocolError error),
  void unregisterRobot(1: string robot) throws (1: ProtocolError error),
  /* Progress of a running task: fraction in [0, 1]. */
  void reportProgress(1: string robot, 2: string run_id, 3: double fraction, 4: string message)
    throws (1: ProtocolError error),
  /* The outcome of a task started with startTask (exactly once per run). */
  void reportResult(1: string robot, 2: TaskResult result) throws (1: ProtocolError error),
  /* A sensor event, e.g. type "PersonDetected"; published on the bus. */
  void publishEvent(1: string robot, 2: Event event) throws (1: ProtocolError error),
  void publishPose(1: RobotPose pose) throws (1: ProtocolError error),
}

/* Calls the gateway makes on a robot node. */
service RobotNode {
  /* Start `task` under `leases`. Refuse (accepted = false) a lease whose
   * epoch is older than the newest seen for that resource, a resource that
   * is not this robot's, or a task the robot cannot run. Returns at once;
   * the outcome follows with RobotGateway.reportResult. */
  StartReply startTask(1: string run_id, 2: Task task, 3: list<Lease> leases),
  /* Stop a running task; it reports status CANCELLED. Unknown runs are ignored. */
  void cancelTask(1: string run_id),
  /* A new lease of one of this robot's resources: raise the fence to its
   * epoch and cancel running tasks that hold an older lease of it. */
  void leaseChanged(1: Lease lease),
  /* Liveness check; returns the robot id. */
  string ping(),
}
