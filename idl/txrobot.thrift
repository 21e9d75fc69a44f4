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

/* A task's outcome as reported by the robot node. */
struct TaskResult {
  1: required string run_id,
  2: required TaskStatus status,
  3: string reason = "",
  /* JSON object with task-specific results (e.g. the user's response). */
  4: string output_json = "{}",
}
