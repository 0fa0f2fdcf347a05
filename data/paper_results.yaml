# The paper's reported results, read from the paper's text and tables:
# Bharadhwaj, Gupta, Tulsiani, Kumar, "Zero-Shot Robot Manipulation from Passive Human Videos".
# Percentages are success rates over 20 real-robot trials per cell unless noted.
source: "Zero-Shot Robot Manipulation from Passive Human Videos (Bharadhwaj et al.), Tables 1-3, Fig. doorfine, Analysis of failures"

table1:
  caption: "Unconditioned model, 20 trials per object; success = the object's state changed (open<->closed), bowl moved without toppling, at least half the veggies moved."
  trials_per_cell: 20
  columns: [drawer, door, toaster, bowl, veggies, average]
  rows:
    uncond: {drawer: 50, door: 45, toaster: 50, bowl: 55, veggies: 50, average: 50}
    uncond-30: {drawer: 10, door: 10, toaster: 15, bowl: 20, veggies: 15, average: 14}

table2:
  caption: "Goal-conditioned model, 20 trials per goal category; top and bottom drawers aggregated."
  trials_per_cell: 20
  columns: [open_drawer, open_door, close_drawer, close_door, move_bowl, move_veggies, average]
  rows:
    goal: {open_drawer: 35, open_door: 30, close_drawer: 35, close_door: 40, move_bowl: 45, move_veggies: 35, average: 37}
    goal-30: {open_drawer: 10, open_door: 5, close_drawer: 10, close_door: 15, move_bowl: 15, move_veggies: 10, average: 11}
    scene_flow: {open_drawer: 15, open_door: 15, close_drawer: 5, close_door: 10, move_bowl: 15, move_veggies: 10, average: 12}

table3:
  caption: "Scene with the bottom drawer half open and the top drawer closed: trials (out of 10) reaching each final configuration."
  columns: [top_open, bottom_open, bottom_close]
  rows:
    uncond: {top_open: [1, 10], bottom_open: [3, 10], bottom_close: [2, 10]}
    goal: {top_open: [3, 10], bottom_open: [4, 10], bottom_close: [4, 10]}

door_histogram:
  caption: "Unconditioned model from a closed door: number of trials (out of 15) per door opening angle."
  trials: 15
  # The figure's bin counts are an image, not in the source text; the text says:
  fraction_nonzero_min: 0.70
  text: "over 70% of the trials open the door to non-zero angle"

failures:
  # "Analysis of failures": shares of all failures.
  uncond: {no_contact: 40, stuck: 60}
  goal: {wrong_goal: 40}
  text: "unconditioned: no contact at the first time-step about 40% of failures, contact but stuck about 60%; goal-conditioned: a third mode, plausible but not the specified goal, about 40% of failures"
