# Answer to one planning request (a grasp PoseArray or a ~/plan_pick call).

std_msgs/Header header            # stamp = the request's grasp PoseArray stamp; frame = base frame
bool success
string message                    # why not, in words, when success is false
int32 grasp_index                 # chosen candidate, -1 when none
geometry_msgs/Pose grasp_pose     # chosen TCP pose at the pick (after its rotation about the grasp axis)
geometry_msgs/Pose place_pose     # chosen TCP pose at the place (after its rotation about the approach axis)
float64 duration                  # s, execution time of the trajectory
float64 planning_time             # s, wall time spent on this request
bool executed                     # the trajectory was published to the driver topic
trajectory_msgs/JointTrajectory trajectory
CandidateResult[] candidates      # one per candidate, in request order
trajectory_msgs/JointTrajectory approach  # the chosen candidate's approach when asked for (empty otherwise):
                                          # from the start state to the pre-grasp, then straight down to the
                                          # grasp, ending at the trajectory's first point
float64 approach_duration         # s, its execution time (0 when none)
