"""Output column names, defined once: the recorder writes them, postprocess reads them.

Run directory layout: docs/architecture.md ("Run directory").
"""

# agents.csv: one row per evacuee
AGENT = "agent"
X0 = "x0"
Y0 = "y0"
V0 = "v0"
EXIT = "exit"          # exit name, empty if the evacuee never got out
T_EXIT = "t_exit"      # s, empty if the evacuee never got out
X_END = "x_end"        # last position (m) of those still inside at the end, else empty
Y_END = "y_end"
FIRST_SIGN = "sign"    # sign whose area the evacuee entered first, empty if none
REDIRECTED = "redirected"  # 1 if that sign sent it away from its nearest exit
GROUP = "group"        # spawn group (name, else index; docs/model.md §8): only in scenes with groups
AGENT_COLUMNS = [AGENT, X0, Y0, V0, EXIT, T_EXIT, X_END, Y_END, FIRST_SIGN, REDIRECTED, GROUP]
# the columns of a scene without spawn groups (every column but the last)
AGENT_COLUMNS_NO_GROUPS = AGENT_COLUMNS[:-1]

# exits.csv: one row per exit
EVACUATED = "evacuated"
COMPLETION_TIME = "completion_time"   # s, time the last evacuee through it left
EXIT_COLUMNS = [EXIT, EVACUATED, COMPLETION_TIME]

# signs.csv: one row per display change (plus the initial display at t = 0)
T = "t"
SIGN = "sign"
DISPLAY = "display"    # "both" or the name of the one exit shown
COUNT_PREFIX = "count_"  # + exit name: the count the sign saw for the route to that exit
SIGN_COLUMNS = [T, SIGN, DISPLAY]  # followed by COUNT_PREFIX + exit columns

# events.csv: one row per exit event that happened (scenes with events or closed exits)
EVENT = "event"            # "close_exit", "open_exit", "avoid" or "block" (§12)
EVENT_TARGET = "target"    # name of the exit, or a block's "x0,x1,y0,y1" (m)
EVENT_COLUMNS = [T, EVENT, EVENT_TARGET]

# trajectories.csv
X = "x"
Y = "y"
VX = "vx"
VY = "vy"
TARGET = "target"      # name of the exit the evacuee heads for
TRAJECTORY_COLUMNS = [T, AGENT, X, Y, VX, VY, TARGET]

# contacts.csv (--forces EVERY_S): one row per evacuee inside and sample
F_CONTACT = "f_contact"      # N, sum of the magnitudes of the normal contact forces on it
F_WALL = "f_wall"            # N, the part of f_contact from wall bodies
N_CONTACTS = "n_contacts"    # its contacts
OVERLAP_MAX = "overlap_max"  # m, its deepest overlap
CONTACT_COLUMNS = [T, AGENT, F_CONTACT, F_WALL, N_CONTACTS, OVERLAP_MAX]

# file names
AGENTS_CSV = "agents.csv"
EXITS_CSV = "exits.csv"
SIGNS_CSV = "signs.csv"
TRAJECTORIES_CSV = "trajectories.csv"
EVENTS_CSV = "events.csv"
CONTACTS_CSV = "contacts.csv"
RUN_JSON = "run.json"

# crowd fields (./run.sh crowd RUN_DIR; postprocess/crowd_fields.py): cells of a square grid
CELL = "cell"                  # cell index, iy * nx + ix (row-major from the scene's lower left)
CELL_AREA = "area"             # m², the walkable part of the cell (raster of sub-points)
DENSITY = "density"            # 1/m², Voronoi (raster) density
SPEED = "speed"                # m/s, mean speed over the cell's Voronoi area
PRESSURE = "pressure"          # 1/s², Helbing's crowd pressure rho Var_t(V)
CONTACT_PER_AREA = "contact_per_area"   # N/m², contact force per area (Voronoi share of f_contact)
FIELDS = [DENSITY, SPEED, PRESSURE, CONTACT_PER_AREA]
CELL_COLUMNS = [CELL, X, Y, CELL_AREA]     # x, y: the cell's centre, m
FIELD_COLUMNS = [T, CELL] + FIELDS               # one row per sample time and walkable cell
FIELD_MAXIMA_COLUMNS = CELL_COLUMNS + FIELDS     # crowd_fields.csv: each field's maximum over the run
FIELD = "field"                # name of a field (one of FIELDS)
VALUE = "value"
WORST_CELL_COLUMNS = [FIELD, CELL, X, Y, T, VALUE]   # crowd_worst_cell.csv
