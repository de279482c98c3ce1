# Outcome of planning one grasp candidate.

uint8 STATUS_SUCCESS=0
uint8 STATUS_IK_FAILED=1
uint8 STATUS_START_IN_COLLISION=2
uint8 STATUS_INFEASIBLE=3
uint8 STATUS_TIMED_OUT=4
uint8 STATUS_PRUNED=5
uint8 STATUS_INVALID_INPUT=6
uint8 STATUS_CHECK_FAILED=7
uint8 STATUS_GOAL_IK_FAILED=8
uint8 STATUS_WORKER_FAILED=9

int32 index                       # position of the candidate in the request
uint8 status                      # one of STATUS_*
float64 duration                  # s, execution time of this candidate's trajectory (0 when none)
float64 planning_time             # s, wall time spent on this candidate
float64 grasp_rotation            # rad, chosen rotation about the grasp axis (TCP x)
float64 place_rotation            # rad, chosen rotation about the place approach axis (TCP z)
float64 baseline_duration         # s, lift/move/lower at UR default speed, grasp and place pose as given (0 when none)
float64 lower_bound               # s, bang-bang bound for this trajectory's own endpoints (0 when none)
string message                    # why, in words, when status is not success; a success's is empty
                                  # unless branch and bound stopped shortening it ("stopped at ... s: ...")
                                  # or its shortest motion failed the check and a repaired one is returned
                                  # ("the ... s motion failed the check (...); this longer one passes", or
                                  # "...; re-solved at every controller step, the same duration passes")
float64 approach_duration         # s, its approach (start state -> pre-grasp -> grasp) when asked for (0 otherwise)
