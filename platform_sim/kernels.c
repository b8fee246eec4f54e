/* The per-period arithmetic of the emulator, compiled: platform_sim._kernels.
 *
 * The plant's common path (a pattern's map over a whole period and its checks, the
 * measurement), the laws (PDF, SMC) with their feedback and filters, the reference's sample,
 * the servo alarms' and the drives' checks, and the in-process loop that strings them
 * together. The graph's nodes call these functions one period at a time through the Python
 * classes, and the in-process run calls them from common_steps, so both execute the same
 * machine code and agree to the bit. Built with -ffp-contract=off and without fast-math:
 * every operation is its one IEEE double operation, in the order written, never fused into a
 * multiply-add or reassociated, wherever the compiler inlines it.
 *
 * Each Python-facing function checks its arguments' types and sizes (ValueError) and
 * computes in place; the layouts of the laws' state and constants vectors are exported as
 * dicts (PDF_STATE, PDF_CONSTANTS, SMC_STATE, SMC_CONSTANTS), which the Python side uses.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

/* contract.STATE_JOINTS' indices (tests/plant checks them against contract.py). */
enum { Y = 0, YAW = 1, SCALE_1 = 6, SCALE_2 = 7 };

/* The longest vector a kernel keeps on its stack (maps' rows and columns, measurements). */
enum { MAX_VECTOR = 4096, MAX_FILTER_ORDER = 64 };

/* What a period reports (machine.py). */
enum { MEASURED = 0, NON_FINITE = 1, BEYOND_TRAVEL = 2, UNCOMMON = 3 };
/* What a law reports (laws/common.py). */
enum { FORCES = 0, NON_FINITE_FORCE = 1 };
enum { PDF_LAW = 0, SMC_LAW = 1 };

/* ---- the plant ------------------------------------------------------------------------- */

/* out = matrix @ w, each row summed in column order. */
static void apply_map(const double *matrix, Py_ssize_t rows, Py_ssize_t columns,
                      const double *w, double *out)
{
    for (Py_ssize_t i = 0; i < rows; i++) {
        const double *row = matrix + i * columns;
        double total = 0.0;
        for (Py_ssize_t j = 0; j < columns; j++)
            total += row[j] * w[j];
        out[i] = total;
    }
}

/* z = matrix @ w; whether the pattern holds throughout: the signs it needs at the end,
 * (z[n + i] > 0) & relevant[i] == signs[i], and every clearance after series_width > 0. */
static int common_cells(const double *matrix, Py_ssize_t rows, Py_ssize_t columns,
                        const double *w, Py_ssize_t n, const char *relevant, const char *signs,
                        Py_ssize_t n_signed, Py_ssize_t series_width, double *z)
{
    apply_map(matrix, rows, columns, w, z);
    for (Py_ssize_t i = 0; i < n_signed; i++)
        if (((z[n + i] > 0.0) && relevant[i]) != (signs[i] != 0))
            return 0;
    for (Py_ssize_t i = series_width; i < rows; i++)
        if (!(z[i] > 0.0))  /* NaN too */
            return 0;
    return 1;
}

typedef struct {
    const double *maps;        /* (pieces, rows, columns): each piece's map over its cells */
    Py_ssize_t pieces, rows, columns;
    const char *new_command;   /* (pieces,): the piece acts with the command after the switch */
    double *w;                 /* the work vector [X, F_cmd, d, 1] (columns) */
    Py_ssize_t first, n;       /* the command's index in w; the state's size */
    int checked;               /* friction: check the pattern (else the free maps) */
    const char *relevant, *signs;
    Py_ssize_t n_signed, series_width;
    double *observed;          /* (series_width - n) */
} Period;

/* One period in the common case, all or nothing: piece p's command (after where
 * new_command[p], else before) into the work vector, then the whole piece by maps[p], its
 * pattern checked throughout unless !checked (no friction). 1: w and observed are the
 * period's end; 0: a piece leaves its pattern (an event, a kink, a clearance) and nothing
 * is changed, the caller steps the period piece by piece. */
static int common_period(const double *before, const double *after, const Period *p)
{
    double trial[p->columns], z[p->rows];
    memcpy(trial, p->w, sizeof trial);
    for (Py_ssize_t piece = 0; piece < p->pieces; piece++) {
        const double *command = p->new_command[piece] ? after : before;
        const double *map = p->maps + piece * p->rows * p->columns;
        trial[p->first] = command[0];
        trial[p->first + 1] = command[1];
        if (p->checked) {
            if (!common_cells(map, p->rows, p->columns, trial, p->n, p->relevant, p->signs,
                              p->n_signed, p->series_width, z))
                return 0;
        } else {
            apply_map(map, p->rows, p->columns, trial, z);
        }
        memcpy(trial, z, p->n * sizeof(double));
    }
    memcpy(p->w, trial, sizeof trial);
    memcpy(p->observed, z + p->n, (p->series_width - p->n) * sizeof(double));
    return 1;
}

typedef struct {
    const double *output;      /* (outputs, n): positions then velocities */
    Py_ssize_t outputs;
    double travel_limit_m, resolution_m;
} Measure;

/* out: the measurement of w[:n] (the scales rounded half to even to the resolution). */
static int measure(const Measure *m, const double *w, Py_ssize_t n, double *out)
{
    double total = 0.0;
    for (Py_ssize_t i = 0; i < n; i++)
        total += w[i];
    if (!isfinite(total))
        return NON_FINITE;
    apply_map(m->output, m->outputs, n, w, out);
    if (fabs(out[Y]) > m->travel_limit_m)
        return BEYOND_TRAVEL;
    out[SCALE_1] = nearbyint(out[SCALE_1] / m->resolution_m) * m->resolution_m;
    out[SCALE_2] = nearbyint(out[SCALE_2] / m->resolution_m) * m->resolution_m;
    return MEASURED;
}

/* commands: before the switch, after it, the clipped command; sent: the last two clipped
 * commands (2 x 2), newest first. */
static void period_commands(double f1, double f2, double limit_n, const double *sent,
                            int delayed, double *commands)
{
    f1 = -limit_n > f1 ? -limit_n : f1;
    f2 = -limit_n > f2 ? -limit_n : f2;
    commands[4] = limit_n < f1 ? limit_n : f1;
    commands[5] = limit_n < f2 ? limit_n : f2;
    memcpy(commands, delayed ? sent + 2 : sent, 2 * sizeof(double));
    memcpy(commands + 2, delayed ? sent : commands + 4, 2 * sizeof(double));
}

/* EmulatedMachine.advance in the common case: UNCOMMON (nothing changed), or the period
 * taken and what measure reports. */
static int common_machine_period(double f1, double f2, double limit_n, double *sent,
                                 int delayed, const Period *p, const Measure *m, double *out)
{
    double commands[6];
    period_commands(f1, f2, limit_n, sent, delayed, commands);
    if (!common_period(commands, commands + 2, p))
        return UNCOMMON;
    memcpy(sent + 2, sent, 2 * sizeof(double));
    memcpy(sent, commands + 4, 2 * sizeof(double));
    return measure(m, p->w, p->n, out);
}

/* ---- the reference and the feedback ------------------------------------------------------ */

/* out: [r_y, r_xi, v_y, v_xi, a_y, a_xi] at time_ns (SampledTrajectory.sample's notes). */
static void sample_reference(const int64_t *times_ns, Py_ssize_t count, const double *table,
                             int64_t time_ns, double *out)
{
    Py_ssize_t low = 0, high = count;  /* the first sample after time_ns */
    while (low < high) {
        Py_ssize_t middle = low + (high - low) / 2;
        if (times_ns[middle] > time_ns)
            high = middle;
        else
            low = middle + 1;
    }
    Py_ssize_t k = low - 1;
    if (k < 0 || k >= count - 1) {
        memcpy(out, table + 6 * (k < 0 ? 0 : count - 1), 6 * sizeof(double));
        return;
    }
    int64_t step_ns = times_ns[k + 1] - times_ns[k];
    double s = (double)(time_ns - times_ns[k]) / (double)step_ns;
    double h = (double)step_ns / 1e9;
    double s2 = s * s, s3 = s * s * s;
    double h00 = 2.0 * s3 - 3.0 * s2 + 1.0, h10 = h * (s3 - 2.0 * s2 + s);
    double h01 = -2.0 * s3 + 3.0 * s2, h11 = h * (s3 - s2);
    double d00 = 6.0 * s2 - 6.0 * s, d10 = 3.0 * s2 - 4.0 * s + 1.0, d11 = 3.0 * s2 - 2.0 * s;
    double rest = 1.0 - s;
    const double *now = table + 6 * k, *after = now + 6;
    for (int joint = 0; joint < 2; joint++) {  /* travel, then yaw */
        double p0 = now[joint], v0 = now[2 + joint], a0 = now[4 + joint];
        double p1 = after[joint], v1 = after[2 + joint], a1 = after[4 + joint];
        out[joint] = h00 * p0 + h10 * v0 + h01 * p1 + h11 * v1;
        out[2 + joint] = d00 * (p0 - p1) / h + d10 * v0 + d11 * v1;
        out[4 + joint] = rest * a0 + s * a1;
    }
}

/* out: (y, v, xi, w, y1, v1, y2, v2) (FeedbackEstimator's notes); previous: the last scale
 * positions and whether there are any (1.0), updated. */
static void feedback_values(int from_scales, double d1, double d2, double period_s,
                            const double *position, const double *velocity, double *previous,
                            double *out)
{
    double scale_1 = position[SCALE_1], scale_2 = position[SCALE_2];
    int seen = previous[2] != 0.0;
    double last_1 = previous[0], last_2 = previous[1];
    previous[0] = scale_1;
    previous[1] = scale_2;
    previous[2] = 1.0;
    if (!from_scales) {
        double y = position[Y], xi = position[YAW], v = velocity[Y], w = velocity[YAW];
        out[0] = y; out[1] = v; out[2] = xi; out[3] = w;
        out[4] = y - d1 * xi; out[5] = v - d1 * w; out[6] = y + d2 * xi; out[7] = v + d2 * w;
        return;
    }
    double v1 = seen ? (scale_1 - last_1) / period_s : 0.0;
    double v2 = seen ? (scale_2 - last_2) / period_s : 0.0;
    double span = d1 + d2;
    out[0] = (d2 * scale_1 + d1 * scale_2) / span;
    out[1] = (d2 * v1 + d1 * v2) / span;
    out[2] = (scale_2 - scale_1) / span;
    out[3] = (v2 - v1) / span;
    out[4] = scale_1; out[5] = v1; out[6] = scale_2; out[7] = v2;
}

/* ---- the laws --------------------------------------------------------------------------- */

/* np.clip of one float: NaN passes, a tie keeps value. */
static double clip(double value, double low, double high)
{
    value = value < low ? low : value;
    return value > high ? high : value;
}

static int finite_pair(const double *forces) { return isfinite(forces[0]) && isfinite(forces[1]); }

typedef struct {
    const double *b, *a;       /* (order + 1,), normalised: a[0] = 1 */
    double *state;             /* (order, channels): transposed direct form II */
    double *last_output;       /* (channels,) */
    Py_ssize_t order, channels;
} Filter;

/* y: one sample of each channel of x through b(z)/a(z). */
static void filter_step(const Filter *f, const double *x, double *y)
{
    for (Py_ssize_t c = 0; c < f->channels; c++) {
        double value = x[c];
        double output = f->order ? f->b[0] * value + f->state[c] : f->b[0] * value;
        for (Py_ssize_t i = 0; i < f->order; i++) {  /* s_i <- s_{i+1} + b_{i+1} x - a_{i+1} y */
            double following = i + 1 < f->order ? f->state[(i + 1) * f->channels + c] : 0.0;
            f->state[i * f->channels + c] = (following + f->b[i + 1] * value)
                                            - f->a[i + 1] * output;
        }
        y[c] = output;
        f->last_output[c] = output;
    }
}

/* The PDF servo's state and constants (laws/pdf.py's module docstring for the law). */
enum { P_Z = 0, P_VELOCITY_COMMAND = 2, P_MOVE = 4, P_PREVIOUS = 6, P_HAS_PREVIOUS = 8,
       P_TICKS = 9, P_SYNC_ERROR = 10, P_SYNC_ALARM = 11, P_FEEDBACK = 12, P_STATE_SIZE = 15 };
enum { PC_RATIO = 0, PC_GAIN_SCALE, PC_PK1V, PC_PK2V, PC_BOUND, PC_ACCELERATION_GAIN,
       PC_VELOCITY_SHARE = 7, PC_LIMIT, PC_INJECTION, PC_PERIOD, PC_KPOS, PC_KVFF,
       PC_POSITION_PERIOD, PC_SYNC_GAIN, PC_SYNC_LIMIT, PC_GEOMETRY, PC_FROM_SCALES = 20, PC_D1,
       PC_D2, PC_SIZE };
/* Injection points: excitation.INJECTION_POINTS' order; none: -1. */
enum { FORCE_INJECTION = 0, VELOCITY_INJECTION = 1, POSITION_INJECTION = 2 };

static int pdf_step(double *state, const double *c, const Filter *torque, const Filter *notch,
                    const double *position, const double *velocity, const double *reference,
                    const double *injected, double *out)
{
    double feedback[8];
    feedback_values(c[PC_FROM_SCALES] != 0.0, c[PC_D1], c[PC_D2], c[PC_PERIOD], position,
                    velocity, state + P_FEEDBACK, feedback);
    double y1 = feedback[4], v1 = feedback[5], y2 = feedback[6], v2 = feedback[7];
    double injection = c[PC_INJECTION];
    const double *r = c + PC_GEOMETRY;
    if (fmod(state[P_TICKS], c[PC_RATIO]) == 0.0) {  /* the position loop */
        double r1 = r[0] * reference[0] + r[1] * reference[1];
        double r2 = r[2] * reference[0] + r[3] * reference[1];
        if (injection == POSITION_INJECTION) {
            r1 = r1 + injected[0];
            r2 = r2 + injected[1];
        }
        int seen = state[P_HAS_PREVIOUS] != 0.0;
        double previous_1 = seen ? state[P_PREVIOUS] : y1;
        double previous_2 = seen ? state[P_PREVIOUS + 1] : y2;
        state[P_PREVIOUS] = r1;
        state[P_PREVIOUS + 1] = r2;
        state[P_HAS_PREVIOUS] = 1.0;
        double sync_error = (y1 - y2) - (r1 - r2);
        double sync = c[PC_SYNC_GAIN] * sync_error / 2.0;
        double move1 = (r1 - previous_1) / c[PC_POSITION_PERIOD];
        double move2 = (r2 - previous_2) / c[PC_POSITION_PERIOD];
        state[P_MOVE] = move1;
        state[P_MOVE + 1] = move2;
        state[P_VELOCITY_COMMAND] = c[PC_KPOS] * (r1 - y1) + c[PC_KVFF] * move1 + sync * -1.0;
        state[P_VELOCITY_COMMAND + 1] = c[PC_KPOS] * (r2 - y2) + c[PC_KVFF] * move2 + sync * 1.0;
        state[P_SYNC_ERROR] = sync_error;
        state[P_SYNC_ALARM] = 0.0 < c[PC_SYNC_LIMIT] && c[PC_SYNC_LIMIT] < fabs(sync_error);
    }
    state[P_TICKS] += 1.0;
    double added1 = injection == VELOCITY_INJECTION ? injected[0] : 0.0;
    double added2 = injection == VELOCITY_INJECTION ? injected[1] : 0.0;
    double bound = c[PC_BOUND], period = c[PC_PERIOD];
    double z1 = clip(state[P_Z] + period * ((state[P_VELOCITY_COMMAND] + added1) - v1), -bound,
                     bound);
    double z2 = clip(state[P_Z + 1] + period * ((state[P_VELOCITY_COMMAND + 1] + added2) - v2),
                     -bound, bound);
    double a1 = r[0] * reference[4] + r[1] * reference[5];
    double a2 = r[2] * reference[4] + r[3] * reference[5];
    double p1 = v1 - c[PC_VELOCITY_SHARE] * state[P_MOVE];  /* less the fed-forward share */
    double p2 = v2 - c[PC_VELOCITY_SHARE] * state[P_MOVE + 1];
    added1 = injection == FORCE_INJECTION ? injected[0] : 0.0;
    added2 = injection == FORCE_INJECTION ? injected[1] : 0.0;
    double g = c[PC_GAIN_SCALE], pk1v = c[PC_PK1V], pk2v = c[PC_PK2V];
    out[0] = g * (pk1v * z1 + pk2v * p1) + c[PC_ACCELERATION_GAIN] * a1 + added1;
    out[1] = g * (pk1v * z2 + pk2v * p2) + c[PC_ACCELERATION_GAIN + 1] * a2 + added2;
    if (!finite_pair(out))
        return NON_FINITE_FORCE;
    state[P_Z] = z1;
    state[P_Z + 1] = z2;
    double filtered[2];
    filter_step(torque, out, filtered);
    filter_step(notch, filtered, out);
    out[0] = clip(out[0], -c[PC_LIMIT], c[PC_LIMIT]);
    out[1] = clip(out[1], -c[PC_LIMIT], c[PC_LIMIT]);
    return finite_pair(out) ? FORCES : NON_FINITE_FORCE;
}

/* The SMC's state and constants (laws/smc.py): H (2 x 4), H A(sgn(v xi)) for sgn = -1, 0, +1
 * (3 x 2 x 4), (HB)^-1 (2 x 2), all row-major; phi_i, k_i; flags, limits, the feedback's. */
enum { S_SLIDING = 0, S_FEEDBACK = 2, S_STATE_SIZE = 5 };
enum { SC_H = 0, SC_HA = 8, SC_HB_INVERSE = 32, SC_PHI = 36, SC_GAINS = 38, SC_SATURATION = 40,
       SC_LIMIT, SC_FROM_SCALES, SC_D1, SC_D2, SC_PERIOD, SC_SIZE };

static double row_times(const double *row, double a, double b, double c, double d)
{
    return row[0] * a + row[1] * b + row[2] * c + row[3] * d;
}

static double sign(double value)  /* np.sign: 0 for either zero, NaN for NaN */
{
    return value > 0.0 ? 1.0 : value < 0.0 ? -1.0 : value == 0.0 ? 0.0 : value;
}

static int smc_step(double *state, const double *c, const double *position,
                    const double *velocity, const double *reference, const double *injected,
                    double *out)
{
    double feedback[8];
    feedback_values(c[SC_FROM_SCALES] != 0.0, c[SC_D1], c[SC_D2], c[SC_PERIOD], position,
                    velocity, state + S_FEEDBACK, feedback);
    double y = feedback[0], v = feedback[1], xi = feedback[2], w = feedback[3];
    double r_y = reference[0], r_xi = reference[1], r_v = reference[2], r_w = reference[3];
    double r_a = reference[4], r_alpha = reference[5];
    double s1 = row_times(c + SC_H, y - r_y, v - r_v, xi - r_xi, w - r_w);
    double s2 = row_times(c + SC_H + 4, y - r_y, v - r_v, xi - r_xi, w - r_w);
    double switch1, switch2;
    if (c[SC_SATURATION] != 0.0) {
        switch1 = clip(s1 / c[SC_PHI], -1.0, 1.0);
        switch2 = clip(s2 / c[SC_PHI + 1], -1.0, 1.0);
    } else {
        switch1 = sign(s1);
        switch2 = sign(s2);
    }
    double product = v * xi;  /* A(sgn(v xi)) */
    const double *model = c + SC_HA + 8 * (product > 0.0 ? 2 : product < 0.0 ? 0 : 1);
    double u1 = row_times(c + SC_H, r_v, r_a, r_w, r_alpha) - row_times(model, y, v, xi, w)
                - c[SC_GAINS] * switch1;
    double u2 = row_times(c + SC_H + 4, r_v, r_a, r_w, r_alpha)
                - row_times(model + 4, y, v, xi, w) - c[SC_GAINS + 1] * switch2;
    out[0] = (c[SC_HB_INVERSE] * u1 + c[SC_HB_INVERSE + 1] * u2) + injected[0];
    out[1] = (c[SC_HB_INVERSE + 2] * u1 + c[SC_HB_INVERSE + 3] * u2) + injected[1];
    if (!finite_pair(out))
        return NON_FINITE_FORCE;
    state[S_SLIDING] = s1;
    state[S_SLIDING + 1] = s2;
    out[0] = clip(out[0], -c[SC_LIMIT], c[SC_LIMIT]);
    out[1] = clip(out[1], -c[SC_LIMIT], c[SC_LIMIT]);
    return FORCES;
}

/* ---- the alarms' and the drives' checks --------------------------------------------------- */

/* Whether a servo alarm latches: the following error beyond its limit (0 = off), or the law's. */
static int alarm_due(double limit_m, double reference_y, double measured_y, int law_alarm)
{
    return (limit_m != 0.0 && fabs(reference_y - measured_y) > limit_m) || law_alarm;
}

/* Count the periods each motor has ended at its limit; whether the saturation alarm is due. */
static int saturation_due(double f1, double f2, double at_limit_n, int64_t *saturated,
                          double period_s, double alarm_s, int latched)
{
    saturated[0] = fabs(f1) >= at_limit_n ? saturated[0] + 1 : 0;
    saturated[1] = fabs(f2) >= at_limit_n ? saturated[1] + 1 : 0;
    int64_t held = saturated[0] >= saturated[1] ? saturated[0] : saturated[1];
    return held > 0 && (double)held * period_s >= alarm_s && !latched;
}

/* ---- the in-process loop ---------------------------------------------------------------- */

typedef struct {
    int64_t *time_ns;          /* (steps,) */
    double *position, *velocity, *applied, *command;  /* (steps, half), (steps, 2) */
    Py_ssize_t half;
} Records;

typedef struct {
    long law;                  /* PDF_LAW or SMC_LAW */
    double *state;
    const double *constants;
    Py_ssize_t state_size;
    Filter torque, notch;      /* the PDF's */
} Law;

typedef struct {
    double following_error_limit_m;
    int servo_alarm;           /* latched: zero force */
    int enabled, latched;      /* the drives' */
    double saturation_alarm_s, at_limit_n, period_s, limit_n;
    int64_t *saturated;
    double *sent;
    int delayed;
} Drive;

/* run_in_process's loop body for the steps in which only the arithmetic happens, each step
 * all or nothing (inprocess.run_common_steps' notes): the step reached, measured updated. */
static Py_ssize_t common_steps(Py_ssize_t k, Py_ssize_t stop, int64_t period_ns,
                               const Records *r, const int64_t *reference_times_ns,
                               Py_ssize_t reference_count, const double *reference_table,
                               Law *law, Drive *d, const Period *p, const Measure *m,
                               double *measured)
{
    Py_ssize_t half = r->half, n = p->n;
    Py_ssize_t torque_size = law->torque.order * law->torque.channels;
    Py_ssize_t notch_size = law->notch.order * law->notch.channels;
    double here[half], ahead[half], out[2 * half], sample[6], forces[2];
    double saved_law[law->state_size], saved_w[p->columns];
    double saved_observed[p->series_width - n + 1];  /* + 1: never a zero-length array */
    size_t observed_size = (p->series_width - n) * sizeof(double);
    double saved_sent[4], saved_torque[torque_size + 1], saved_notch[notch_size + 1];
    double saved_torque_last[2], saved_notch_last[2];
    int64_t saved_saturated[2];
    const double no_injection[2] = {0.0, 0.0};
    memcpy(here, measured, sizeof here);
    memcpy(ahead, measured + half, sizeof ahead);
    for (Py_ssize_t step = k; step < stop; step++) {
        memcpy(saved_law, law->state, sizeof saved_law);
        memcpy(saved_w, p->w, sizeof saved_w);
        memcpy(saved_observed, p->observed, observed_size);
        memcpy(saved_sent, d->sent, sizeof saved_sent);
        memcpy(saved_saturated, d->saturated, sizeof saved_saturated);
        memcpy(saved_torque, law->torque.state, torque_size * sizeof(double));
        memcpy(saved_notch, law->notch.state, notch_size * sizeof(double));
        memcpy(saved_torque_last, law->torque.last_output, sizeof saved_torque_last);
        memcpy(saved_notch_last, law->notch.last_output, sizeof saved_notch_last);
        r->time_ns[step] = step * period_ns;
        memcpy(r->position + step * half, here, sizeof here);
        memcpy(r->velocity + step * half, ahead, sizeof ahead);
        memcpy(r->applied + step * 2, p->w + n - 2, 2 * sizeof(double));
        sample_reference(reference_times_ns, reference_count, reference_table,
                         r->time_ns[step], sample);
        int taken = isfinite(sample[0] + sample[1] + sample[2] + sample[3] + sample[4]
                             + sample[5]);
        int law_alarm = 0;
        if (taken && law->law == PDF_LAW) {
            taken = pdf_step(law->state, law->constants, &law->torque, &law->notch, here, ahead,
                             sample, no_injection, forces) == FORCES;
            law_alarm = law->state[P_SYNC_ALARM] != 0.0;
        } else if (taken) {
            taken = smc_step(law->state, law->constants, here, ahead, sample, no_injection,
                             forces) == FORCES;
        }
        if (taken && d->servo_alarm)
            forces[0] = forces[1] = 0.0;
        else if (taken)
            taken = !alarm_due(d->following_error_limit_m, sample[0], here[Y], law_alarm);
        if (taken) {
            memcpy(r->command + step * 2, forces, sizeof forces);
            if (!d->enabled) {  /* zero force, the pending commands discarded */
                forces[0] = forces[1] = 0.0;
                if (d->delayed)
                    d->sent[0] = d->sent[1] = 0.0;
            }
            taken = common_machine_period(forces[0], forces[1], d->limit_n, d->sent, d->delayed,
                                          p, m, out) == MEASURED;
        }
        if (taken && d->saturation_alarm_s != 0.0)
            taken = !saturation_due(p->w[n - 2], p->w[n - 1], d->at_limit_n, d->saturated,
                                    d->period_s, d->saturation_alarm_s, d->latched);
        if (!taken) {
            memcpy(law->state, saved_law, sizeof saved_law);
            memcpy(p->w, saved_w, sizeof saved_w);
            memcpy(p->observed, saved_observed, observed_size);
            memcpy(d->sent, saved_sent, sizeof saved_sent);
            memcpy(d->saturated, saved_saturated, sizeof saved_saturated);
            memcpy(law->torque.state, saved_torque, torque_size * sizeof(double));
            memcpy(law->notch.state, saved_notch, notch_size * sizeof(double));
            memcpy(law->torque.last_output, saved_torque_last, sizeof saved_torque_last);
            memcpy(law->notch.last_output, saved_notch_last, sizeof saved_notch_last);
            memcpy(measured, here, sizeof here);
            memcpy(measured + half, ahead, sizeof ahead);
            return step;
        }
        memcpy(here, out, sizeof here);
        memcpy(ahead, out + half, sizeof ahead);
    }
    memcpy(measured, here, sizeof here);
    memcpy(measured + half, ahead, sizeof ahead);
    return stop;
}

/* ---- Python's side: arguments ------------------------------------------------------------- */

typedef struct {
    Py_buffer views[32];
    int count;
} Views;

static void release(Views *views)
{
    for (int i = 0; i < views->count; i++)
        PyBuffer_Release(&views->views[i]);
    views->count = 0;
}

/* A C-contiguous array argument of ``kind`` ('d' float64, '?' bool, 'q' int64) and ``ndim``
 * dimensions (its shape in ``shape``), writable if asked; NULL with ValueError otherwise, and
 * NULL at once after an earlier argument's error. */
static void *array(Views *views, PyObject *object, const char *name, char kind, int ndim,
                   int writable, Py_ssize_t *shape)
{
    if (PyErr_Occurred())
        return NULL;
    if (views->count == (int)(sizeof views->views / sizeof views->views[0])) {
        PyErr_Format(PyExc_ValueError, "%s: too many array arguments", name);
        return NULL;
    }
    Py_buffer *view = &views->views[views->count];
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(object, view, flags) != 0) {
        PyErr_Format(PyExc_ValueError, "%s: need a C-contiguous%s array", name,
                     writable ? " writable" : "");
        return NULL;
    }
    views->count++;
    const char *format = view->format ? view->format : "B";
    const char *code_at = format;
    if (*code_at == '@' || *code_at == '=' || (*code_at == '<' && PY_LITTLE_ENDIAN)
        || (*code_at == '>' && PY_BIG_ENDIAN))
        code_at++;  /* the native byte order */
    char code = strlen(code_at) == 1 ? code_at[0] : '\0';
    int fits = kind == 'd' ? code == 'd' && view->itemsize == 8
             : kind == '?' ? code == '?' && view->itemsize == 1
             : (code == 'q' || code == 'l') && view->itemsize == 8;
    if (!fits || view->ndim != ndim) {
        PyErr_Format(PyExc_ValueError, "%s: need a %d-D %s array, got format %s and %d-D",
                     name, ndim, kind == 'd' ? "float64" : kind == '?' ? "bool" : "int64",
                     format, view->ndim);
        return NULL;
    }
    for (int i = 0; i < ndim; i++)
        shape[i] = view->shape[i];
    return view->buf;
}

static double number(PyObject *object)
{
    return PyErr_Occurred() ? 0.0 : PyFloat_AsDouble(object);
}

static long long integer(PyObject *object)
{
    return PyErr_Occurred() ? 0 : PyLong_AsLongLong(object);
}

static int flag(PyObject *object)
{
    return PyErr_Occurred() ? 0 : PyObject_IsTrue(object);
}

/* A size condition of the arguments, else ValueError. */
static int require(int condition, const char *what)
{
    if (!PyErr_Occurred() && !condition)
        PyErr_Format(PyExc_ValueError, "kernel arguments: %s", what);
    return !PyErr_Occurred();
}

static int arity(const char *name, Py_ssize_t nargs, Py_ssize_t expected)
{
    if (nargs != expected) {
        PyErr_Format(PyExc_TypeError, "%s: takes %zd arguments, got %zd", name, expected,
                     nargs);
        return 0;
    }
    return 1;
}

/* A wrapper's frame: its array views, its arity check; its return, the views released. */
#define ARGUMENTS(name, expected)                                                         \
    Views v = {.count = 0};                                                               \
    if (!arity(name, nargs, expected))                                                    \
        return NULL
#define RETURN(value)                                                                     \
    do {                                                                                  \
        release(&v);                                                                      \
        return PyErr_Occurred() ? NULL : (value);                                         \
    } while (0)

/* Period from args[0:10]: maps, new_command, w, first, n, checked, relevant, signs,
 * series_width, observed. */
static void period_arguments(Views *v, PyObject *const *args, Period *p)
{
    Py_ssize_t maps[3] = {0}, pieces = 0, work = 0, relevant = 0, signs = 0, observed = 0;
    p->maps = array(v, args[0], "maps", 'd', 3, 0, maps);
    p->new_command = array(v, args[1], "new_command", '?', 1, 0, &pieces);
    p->w = array(v, args[2], "w", 'd', 1, 1, &work);
    p->first = integer(args[3]);
    p->n = integer(args[4]);
    p->checked = flag(args[5]);
    p->relevant = array(v, args[6], "relevant", '?', 1, 0, &relevant);
    p->signs = array(v, args[7], "signs", '?', 1, 0, &signs);
    p->series_width = integer(args[8]);
    p->observed = array(v, args[9], "observed", 'd', 1, 1, &observed);
    p->pieces = maps[0];
    p->rows = maps[1];
    p->columns = maps[2];
    p->n_signed = signs;
    require(pieces == maps[0] && pieces > 0 && 0 < maps[1] && maps[1] <= MAX_VECTOR
            && 0 < maps[2] && maps[2] <= MAX_VECTOR && work == maps[2] && p->first >= 0
            && p->first + 2 <= work && p->n >= 0 && p->n <= work
            && relevant == signs && p->series_width <= maps[1]
            && p->n + signs <= p->series_width && observed == p->series_width - p->n
            && (!p->checked || p->n + signs <= maps[1]),
            "the period's maps, work vector, signs and observations do not fit");
}

/* Measure from args[0:3] (output, travel limit, resolution), for a state of n. */
static void measure_arguments(Views *v, PyObject *const *args, Py_ssize_t n, Measure *m)
{
    Py_ssize_t shape[2] = {0};
    m->output = array(v, args[0], "output", 'd', 2, 0, shape);
    m->outputs = shape[0];
    m->travel_limit_m = number(args[1]);
    m->resolution_m = number(args[2]);
    require(shape[1] == n && shape[0] >= 2 * (SCALE_2 + 1) && shape[0] % 2 == 0
            && shape[0] <= MAX_VECTOR,
            "the output matrix does not fit the state");
}

static void filter_arguments(Views *v, PyObject *const *args, Filter *f)
{
    Py_ssize_t b = 0, a = 0, state[2] = {0}, last = 0;
    f->b = array(v, args[0], "b", 'd', 1, 0, &b);
    f->a = array(v, args[1], "a", 'd', 1, 0, &a);
    f->state = array(v, args[2], "filter state", 'd', 2, 1, state);
    f->last_output = array(v, args[3], "last output", 'd', 1, 1, &last);
    f->order = state[0];
    f->channels = state[1];
    require(b == state[0] + 1 && a == b && last == state[1] && state[0] <= MAX_FILTER_ORDER,
            "the filter's coefficients, state and last output do not fit");
}

/* ---- Python's side: the functions --------------------------------------------------------- */

static PyObject *py_apply_map(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    ARGUMENTS("apply_map", 3);
    Py_ssize_t matrix_shape[2] = {0}, w_size = 0, out_size = 0;
    const double *matrix = array(&v, args[0], "matrix", 'd', 2, 0, matrix_shape);
    const double *w = array(&v, args[1], "w", 'd', 1, 0, &w_size);
    double *out = array(&v, args[2], "out", 'd', 1, 1, &out_size);
    if (require(w_size >= matrix_shape[1] && out_size == matrix_shape[0],
                "matrix, w and out do not fit"))
        apply_map(matrix, matrix_shape[0], matrix_shape[1], w, out);
    RETURN(Py_NewRef(Py_None));
}

static PyObject *py_common_cells(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    ARGUMENTS("common_cells", 7);
    Py_ssize_t matrix_shape[2] = {0}, w_size = 0, relevant = 0, signs = 0, z_size = 0;
    int holds = 0;
    const double *matrix = array(&v, args[0], "matrix", 'd', 2, 0, matrix_shape);
    const double *w = array(&v, args[1], "w", 'd', 1, 0, &w_size);
    Py_ssize_t n = integer(args[2]);
    const char *relevant_signs = array(&v, args[3], "relevant", '?', 1, 0, &relevant);
    const char *needed = array(&v, args[4], "signs", '?', 1, 0, &signs);
    Py_ssize_t series_width = integer(args[5]);
    double *z = array(&v, args[6], "z", 'd', 1, 1, &z_size);
    if (require(w_size >= matrix_shape[1] && z_size == matrix_shape[0] && relevant == signs
                && n >= 0 && series_width >= 0 && n + signs <= z_size && series_width <= z_size,
                "matrix, w, signs and z do not fit"))
        holds = common_cells(matrix, matrix_shape[0], matrix_shape[1], w, n, relevant_signs,
                             needed, signs, series_width, z);
    RETURN(PyBool_FromLong(holds));
}

static PyObject *py_measure(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    ARGUMENTS("measure", 6);
    Measure m;
    Py_ssize_t w_size = 0, out_size = 0;
    int status = 0;
    double *w = array(&v, args[0], "w", 'd', 1, 0, &w_size);
    Py_ssize_t n = integer(args[1]);
    measure_arguments(&v, args + 2, n, &m);
    double *out = array(&v, args[5], "out", 'd', 1, 1, &out_size);
    if (require(n <= w_size && out_size == m.outputs, "w and out do not fit the output"))
        status = measure(&m, w, n, out);
    RETURN(PyLong_FromLong(status));
}

static PyObject *py_period_commands(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    ARGUMENTS("period_commands", 6);
    Py_ssize_t sent_shape[2] = {0}, commands_shape[2] = {0};
    double f1 = number(args[0]), f2 = number(args[1]), limit = number(args[2]);
    const double *sent = array(&v, args[3], "sent", 'd', 2, 0, sent_shape);
    int delayed = flag(args[4]);
    double *commands = array(&v, args[5], "commands", 'd', 2, 1, commands_shape);
    if (require(sent_shape[0] == 2 && sent_shape[1] == 2 && commands_shape[0] == 3
                && commands_shape[1] == 2, "sent must be (2, 2) and commands (3, 2)"))
        period_commands(f1, f2, limit, sent, delayed, commands);
    RETURN(Py_NewRef(Py_None));
}

static PyObject *py_common_machine_period(PyObject *self, PyObject *const *args,
                                          Py_ssize_t nargs)
{
    ARGUMENTS("common_machine_period", 19);
    Period p;
    Measure m;
    Py_ssize_t sent_shape[2] = {0}, out_size = 0;
    int status = UNCOMMON;
    double f1 = number(args[0]), f2 = number(args[1]), limit = number(args[2]);
    double *sent = array(&v, args[3], "sent", 'd', 2, 1, sent_shape);
    int delayed = flag(args[4]);
    period_arguments(&v, args + 5, &p);
    measure_arguments(&v, args + 15, p.n, &m);
    double *out = array(&v, args[18], "out", 'd', 1, 1, &out_size);
    if (require(sent_shape[0] == 2 && sent_shape[1] == 2 && out_size == m.outputs,
                "sent must be (2, 2) and out fit the output"))
        status = common_machine_period(f1, f2, limit, sent, delayed, &p, &m, out);
    RETURN(PyLong_FromLong(status));
}

static PyObject *py_sample_reference(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    ARGUMENTS("sample_reference", 4);
    Py_ssize_t count = 0, table_shape[2] = {0}, out_size = 0;
    const int64_t *times = array(&v, args[0], "times_ns", 'q', 1, 0, &count);
    const double *table = array(&v, args[1], "table", 'd', 2, 0, table_shape);
    int64_t time_ns = integer(args[2]);
    double *out = array(&v, args[3], "out", 'd', 1, 1, &out_size);
    if (require(count > 0 && table_shape[0] == count && table_shape[1] == 6 && out_size == 6,
                "the trajectory's times (P,), table (P, 6) and out (6,) do not fit"))
        sample_reference(times, count, table, time_ns, out);
    RETURN(Py_NewRef(Py_None));
}

/* Position and velocity (2 (SCALE_2 + 1) entries in all) of a measurement. */
static int measurement_fits(Py_ssize_t position, Py_ssize_t velocity)
{
    return require(position == velocity && position >= SCALE_2 + 1,
                   "position and velocity must have the state's joints");
}

static PyObject *py_feedback_values(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    ARGUMENTS("feedback_values", 8);
    Py_ssize_t position_size = 0, velocity_size = 0, previous = 0, out_size = 0;
    int from_scales = flag(args[0]);
    double d1 = number(args[1]), d2 = number(args[2]), period = number(args[3]);
    const double *position = array(&v, args[4], "position", 'd', 1, 0, &position_size);
    const double *velocity = array(&v, args[5], "velocity", 'd', 1, 0, &velocity_size);
    double *memory = array(&v, args[6], "previous", 'd', 1, 1, &previous);
    double *out = array(&v, args[7], "out", 'd', 1, 1, &out_size);
    if (measurement_fits(position_size, velocity_size)
        && require(previous == 3 && out_size == 8, "previous must be (3,) and out (8,)"))
        feedback_values(from_scales, d1, d2, period, position, velocity, memory, out);
    RETURN(Py_NewRef(Py_None));
}

static PyObject *py_filter_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    ARGUMENTS("filter_step", 6);
    Filter f;
    Py_ssize_t x_size = 0, y_size = 0;
    filter_arguments(&v, args, &f);
    const double *x = array(&v, args[4], "x", 'd', 1, 0, &x_size);
    double *y = array(&v, args[5], "y", 'd', 1, 1, &y_size);
    if (require(x_size == f.channels && y_size == f.channels, "x and y must have the channels"))
        filter_step(&f, x, y);
    RETURN(Py_NewRef(Py_None));
}

/* The law's inputs from args[0:4]: position, velocity, reference, injected; then out. */
static void law_inputs(Views *v, PyObject *const *args, const double **inputs, double **out)
{
    Py_ssize_t position = 0, velocity = 0, reference = 0, injected = 0, out_size = 0;
    inputs[0] = array(v, args[0], "position", 'd', 1, 0, &position);
    inputs[1] = array(v, args[1], "velocity", 'd', 1, 0, &velocity);
    inputs[2] = array(v, args[2], "reference", 'd', 1, 0, &reference);
    inputs[3] = array(v, args[3], "injected", 'd', 1, 0, &injected);
    *out = array(v, args[4], "out", 'd', 1, 1, &out_size);
    if (measurement_fits(position, velocity))
        require(reference == 6 && injected == 2 && out_size == 2,
                "reference must be (6,), injected and out (2,)");
}

static PyObject *py_pdf_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    ARGUMENTS("pdf_step", 15);
    Filter torque, notch;
    Py_ssize_t state_size = 0, constants_size = 0;
    const double *inputs[4];
    double *out;
    int status = 0;
    double *state = array(&v, args[0], "state", 'd', 1, 1, &state_size);
    const double *constants = array(&v, args[1], "constants", 'd', 1, 0, &constants_size);
    filter_arguments(&v, args + 2, &torque);
    filter_arguments(&v, args + 6, &notch);
    law_inputs(&v, args + 10, inputs, &out);
    if (require(state_size == P_STATE_SIZE && constants_size == PC_SIZE
                && torque.channels == 2 && notch.channels == 2,
                "the PDF's state, constants or filters do not fit"))
        status = pdf_step(state, constants, &torque, &notch, inputs[0], inputs[1], inputs[2],
                          inputs[3], out);
    RETURN(PyLong_FromLong(status));
}

static PyObject *py_smc_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    ARGUMENTS("smc_step", 7);
    Py_ssize_t state_size = 0, constants_size = 0;
    const double *inputs[4];
    double *out;
    int status = 0;
    double *state = array(&v, args[0], "state", 'd', 1, 1, &state_size);
    const double *constants = array(&v, args[1], "constants", 'd', 1, 0, &constants_size);
    law_inputs(&v, args + 2, inputs, &out);
    if (require(state_size == S_STATE_SIZE && constants_size == SC_SIZE,
                "the SMC's state or constants do not fit"))
        status = smc_step(state, constants, inputs[0], inputs[1], inputs[2], inputs[3], out);
    RETURN(PyLong_FromLong(status));
}

static PyObject *py_alarm_due(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (!arity("alarm_due", nargs, 4))
        return NULL;
    int due = alarm_due(number(args[0]), number(args[1]), number(args[2]), flag(args[3]));
    return PyErr_Occurred() ? NULL : PyBool_FromLong(due);
}

static PyObject *py_saturation_due(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    ARGUMENTS("saturation_due", 7);
    Py_ssize_t size = 0;
    int due = 0;
    double f1 = number(args[0]), f2 = number(args[1]), at_limit = number(args[2]);
    int64_t *saturated = array(&v, args[3], "saturated", 'q', 1, 1, &size);
    double period = number(args[4]), alarm = number(args[5]);
    int latched = flag(args[6]);
    if (require(size == 2, "saturated must be (2,)"))
        due = saturation_due(f1, f2, at_limit, saturated, period, alarm, latched);
    RETURN(PyBool_FromLong(due));
}

/* common_steps(k, stop, period_ns, time_ns, position, velocity, applied, command,
 *              reference_times_ns, reference_table, law, law_state, law_constants,
 *              torque (b, a, state, last), notch (b, a, state, last),
 *              following_error_limit_m, servo_alarm, enabled, latched, saturation_alarm_s,
 *              at_limit_n, saturated, period_s, limit_n, sent, delayed,
 *              <the period's 10>, <the measure's 3>, measured) -> the step reached */
static PyObject *py_common_steps(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    ARGUMENTS("common_steps", 46);
    Records r;
    Law law;
    Drive d;
    Period p;
    Measure m;
    Py_ssize_t steps = 0, position[2] = {0}, velocity[2] = {0}, applied[2] = {0};
    Py_ssize_t command[2] = {0}, reference_count = 0, table[2] = {0}, state = 0, constants = 0;
    Py_ssize_t saturated = 0, sent[2] = {0}, measured_size = 0, reached = 0;
    Py_ssize_t k = integer(args[0]), stop = integer(args[1]);
    int64_t period_ns = integer(args[2]);
    r.time_ns = array(&v, args[3], "time_ns", 'q', 1, 1, &steps);
    r.position = array(&v, args[4], "position", 'd', 2, 1, position);
    r.velocity = array(&v, args[5], "velocity", 'd', 2, 1, velocity);
    r.applied = array(&v, args[6], "applied", 'd', 2, 1, applied);
    r.command = array(&v, args[7], "command", 'd', 2, 1, command);
    r.half = position[1];
    const int64_t *reference_times = array(&v, args[8], "reference times", 'q', 1, 0,
                                           &reference_count);
    const double *reference_table = array(&v, args[9], "reference table", 'd', 2, 0, table);
    law.law = integer(args[10]);
    law.state = array(&v, args[11], "law state", 'd', 1, 1, &state);
    law.constants = array(&v, args[12], "law constants", 'd', 1, 0, &constants);
    law.state_size = state;
    filter_arguments(&v, args + 13, &law.torque);
    filter_arguments(&v, args + 17, &law.notch);
    d.following_error_limit_m = number(args[21]);
    d.servo_alarm = flag(args[22]);
    d.enabled = flag(args[23]);
    d.latched = flag(args[24]);
    d.saturation_alarm_s = number(args[25]);
    d.at_limit_n = number(args[26]);
    d.saturated = array(&v, args[27], "saturated", 'q', 1, 1, &saturated);
    d.period_s = number(args[28]);
    d.limit_n = number(args[29]);
    d.sent = array(&v, args[30], "sent", 'd', 2, 1, sent);
    d.delayed = flag(args[31]);
    period_arguments(&v, args + 32, &p);
    measure_arguments(&v, args + 42, p.n, &m);
    double *measured = array(&v, args[45], "measured", 'd', 1, 1, &measured_size);
    int law_fits = law.law == PDF_LAW ? state == P_STATE_SIZE && constants == PC_SIZE
                 : law.law == SMC_LAW && state == S_STATE_SIZE && constants == SC_SIZE;
    if (require(0 <= k && k <= stop && stop <= steps && position[0] == steps
                && velocity[0] == steps && velocity[1] == r.half && applied[0] == steps
                && applied[1] == 2 && command[0] == steps && command[1] == 2
                && 2 * r.half == m.outputs && measured_size == m.outputs
                && reference_count > 0 && table[0] == reference_count && table[1] == 6
                && law_fits && law.torque.channels == 2 && law.notch.channels == 2
                && saturated == 2 && sent[0] == 2 && sent[1] == 2 && p.n >= 2,
                "the records, reference, law, drives and measurement do not fit"))
        reached = common_steps(k, stop, period_ns, &r, reference_times, reference_count,
                               reference_table, &law, &d, &p, &m, measured);
    RETURN(PyLong_FromSsize_t(reached));
}

#define FUNCTION(name, doc) {#name, (PyCFunction)(void (*)(void))py_##name, METH_FASTCALL, doc}

static PyMethodDef methods[] = {
    FUNCTION(apply_map, "apply_map(matrix, w, out): out = matrix @ w, rows summed in column"
                        " order."),
    FUNCTION(common_cells, "common_cells(matrix, w, n, relevant, signs, series_width, z):"
                           " z = matrix @ w; whether the pattern holds throughout."),
    FUNCTION(measure, "measure(w, n, output, travel_limit_m, resolution_m, out): status."),
    FUNCTION(period_commands, "period_commands(f1, f2, limit_n, sent, delayed, commands)."),
    FUNCTION(common_machine_period, "common_machine_period(f1, f2, limit_n, sent, delayed,"
                                    " <period>, output, travel_limit_m, resolution_m, out):"
                                    " status."),
    FUNCTION(sample_reference, "sample_reference(times_ns, table, time_ns, out)."),
    FUNCTION(feedback_values, "feedback_values(from_scales, d1_m, d2_m, period_s, position,"
                              " velocity, previous, out)."),
    FUNCTION(filter_step, "filter_step(b, a, state, last_output, x, y)."),
    FUNCTION(pdf_step, "pdf_step(state, constants, torque (4), notch (4), position, velocity,"
                       " reference, injected, out): status."),
    FUNCTION(smc_step, "smc_step(state, constants, position, velocity, reference, injected,"
                       " out): status."),
    FUNCTION(alarm_due, "alarm_due(limit_m, reference_y, measured_y, law_alarm)."),
    FUNCTION(saturation_due, "saturation_due(f1, f2, at_limit_n, saturated, period_s, alarm_s,"
                             " latched)."),
    FUNCTION(common_steps, "common_steps(...): run_in_process's common steps; the step"
                           " reached."),
    {NULL, NULL, 0, NULL},
};

static int add_layout(PyObject *module, const char *name, const char *const *names,
                      const int *indices, int count)
{
    PyObject *layout = PyDict_New();
    if (layout == NULL)
        return -1;
    for (int i = 0; i < count; i++) {
        PyObject *index = PyLong_FromLong(indices[i]);
        if (index == NULL || PyDict_SetItemString(layout, names[i], index) < 0) {
            Py_XDECREF(index);
            Py_DECREF(layout);
            return -1;
        }
        Py_DECREF(index);
    }
    return PyModule_AddObject(module, name, layout) < 0 ? (Py_DECREF(layout), -1) : 0;
}

#define LAYOUT(module, name, ...)                                                         \
    do {                                                                                  \
        static const char *const names_[] = {__VA_ARGS__};                                \
        static const int indices_[] = {name##_INDICES};                                   \
        if (add_layout(module, #name, names_, indices_,                                   \
                       (int)(sizeof indices_ / sizeof indices_[0])) < 0)                  \
            return -1;                                                                    \
    } while (0)

#define PDF_STATE_INDICES P_Z, P_VELOCITY_COMMAND, P_MOVE, P_PREVIOUS, P_HAS_PREVIOUS, \
    P_TICKS, P_SYNC_ERROR, P_SYNC_ALARM, P_FEEDBACK, P_STATE_SIZE
#define PDF_CONSTANTS_INDICES PC_RATIO, PC_GAIN_SCALE, PC_PK1V, PC_PK2V, PC_BOUND,       \
    PC_ACCELERATION_GAIN, PC_VELOCITY_SHARE, PC_LIMIT, PC_INJECTION, PC_PERIOD, PC_KPOS, \
    PC_KVFF, PC_POSITION_PERIOD, PC_SYNC_GAIN, PC_SYNC_LIMIT, PC_GEOMETRY, PC_FROM_SCALES, \
    PC_D1, PC_D2, PC_SIZE
#define SMC_STATE_INDICES S_SLIDING, S_FEEDBACK, S_STATE_SIZE
#define SMC_CONSTANTS_INDICES SC_H, SC_HA, SC_HB_INVERSE, SC_PHI, SC_GAINS, SC_SATURATION, \
    SC_LIMIT, SC_FROM_SCALES, SC_D1, SC_D2, SC_PERIOD, SC_SIZE
#define STATUS_INDICES MEASURED, NON_FINITE, BEYOND_TRAVEL, UNCOMMON, FORCES, NON_FINITE_FORCE, \
    PDF_LAW, SMC_LAW, FORCE_INJECTION, VELOCITY_INJECTION, POSITION_INJECTION
#define STATE_JOINTS_INDICES Y, YAW, SCALE_1, SCALE_2

static int exec_module(PyObject *module)
{
    LAYOUT(module, PDF_STATE, "integrator", "velocity_command", "move", "previous",
           "has_previous", "ticks", "sync_error", "sync_alarm", "feedback", "size");
    LAYOUT(module, PDF_CONSTANTS, "ratio", "gain_scale", "pk1v", "pk2v", "bound",
           "acceleration_gain", "velocity_share", "limit", "injection", "period", "kpos",
           "kvff", "position_period", "sync_gain", "sync_limit", "geometry", "from_scales",
           "d1", "d2", "size");
    LAYOUT(module, SMC_STATE, "sliding", "feedback", "size");
    LAYOUT(module, SMC_CONSTANTS, "h", "ha", "hb_inverse", "phi", "gains", "saturation",
           "limit", "from_scales", "d1", "d2", "period", "size");
    LAYOUT(module, STATUS, "measured", "non_finite", "beyond_travel", "uncommon", "forces",
           "non_finite_force", "pdf_law", "smc_law", "force_injection", "velocity_injection",
           "position_injection");
    LAYOUT(module, STATE_JOINTS, "platform_y", "platform_yaw", "scale_1", "scale_2");
    return 0;
}

static PyModuleDef_Slot slots[] = {{Py_mod_exec, exec_module}, {0, NULL}};

static struct PyModuleDef module_definition = {
    PyModuleDef_HEAD_INIT, "_kernels",
    "The per-period arithmetic, compiled (platform_sim/kernels.c).", 0, methods, slots,
    NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__kernels(void) { return PyModuleDef_Init(&module_definition); }
