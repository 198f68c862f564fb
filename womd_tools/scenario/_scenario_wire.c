/* One pass over a serialized waymo.open_dataset.Scenario, straight into flat arrays.
 *
 * The protobuf API parses a scenario in about 1.5 ms, but reading its ~10 000 map points
 * and ~7 500 track states back out through Python attribute access costs several times
 * that. This walker reads the wire bytes once and appends every field the typed Scenario
 * holds to growable buffers, which Python turns into numpy arrays without another copy.
 *
 * It decodes a strict subset of the wire format: the encodings protobuf itself writes.
 * Anything else - a truncated or malformed field, a group, a field with the wrong wire
 * type, an enum value the proto does not declare (proto2 keeps those as unknown fields), a
 * singular sub-message or a oneof member given twice (protobuf would merge them), the
 * lidar and camera fields this code does not read - makes it return None, and the caller
 * takes the protobuf API path, which is the reference. So a record this walker accepts
 * decodes exactly as protobuf would decode it; one it declines decodes as before.
 *
 * Field numbers are those of scenario.proto and map.proto (waymo-open-dataset 1.6).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* ---- growable byte buffers ---------------------------------------------------------- */

typedef struct {
    char *data;
    Py_ssize_t size, capacity;
} Buf;

static int buf_grow(Buf *b, Py_ssize_t extra) {
    if (b->size + extra <= b->capacity) return 0;
    Py_ssize_t capacity = b->capacity ? b->capacity : 256;
    while (capacity < b->size + extra) capacity *= 2;
    char *data = realloc(b->data, (size_t)capacity);
    if (data == NULL) return -1;
    b->data = data;
    b->capacity = capacity;
    return 0;
}

static int buf_put(Buf *b, const void *value, Py_ssize_t size) {
    if (buf_grow(b, size) < 0) return -1;
    memcpy(b->data + b->size, value, (size_t)size);
    b->size += size;
    return 0;
}

static int put_i64(Buf *b, int64_t v) { return buf_put(b, &v, 8); }
static int put_f64(Buf *b, double v) { return buf_put(b, &v, 8); }

/* Every output, in the order Python reads them (see OUTPUT_NAMES). */
enum {
    TIMESTAMPS,        /* f64 */
    TRACK_IDS,         /* i64, per track */
    TRACK_TYPES,       /* i64 */
    TRACK_STATES,      /* i64: number of states, per track */
    STATE_XYZ,         /* f64 x3, per state */
    STATE_BOX,         /* f32 x6: length width height heading velocity_x velocity_y */
    STATE_VALID,       /* u8 */
    SIGNAL_ROWS,       /* i64 x3: step, lane, state */
    SIGNAL_STOPS,      /* f64 x3 */
    PREDICT_ROWS,      /* i64 x2: track_index, difficulty */
    INTEREST,          /* i64 */
    FEATURE_IDS,       /* i64, per map feature (every kind, file order) */
    FEATURE_KINDS,     /* i64: the oneof member's field number, 0 for none */
    FEATURE_TYPES,     /* i64: the lane / road line / road edge type, else 0 */
    FEATURE_POINTS,    /* i64: number of points (polyline, polygon; 1 for a stop sign) */
    POINTS,            /* f64 x3, feature after feature */
    LANE_SPEED,        /* f64 speed_limit_mph, per lane */
    LANE_INTERP,       /* u8 interpolating, per lane */
    LANE_ENTRY_COUNT, LANE_ENTRY,   /* i64 per lane; i64 values */
    LANE_EXIT_COUNT, LANE_EXIT,
    LANE_LEFT_N_COUNT, LANE_LEFT_N, /* i64 x5 rows: NeighborField order */
    LANE_RIGHT_N_COUNT, LANE_RIGHT_N,
    LANE_LEFT_B_COUNT, LANE_LEFT_B, /* i64 x4 rows: BoundaryField order */
    LANE_RIGHT_B_COUNT, LANE_RIGHT_B,
    SIGN_LANE_COUNT, SIGN_LANES,    /* i64 per stop sign; i64 values */
    NUM_OUTPUTS
};

typedef struct {
    Buf out[NUM_OUTPUTS];
    const char *scenario_id;
    Py_ssize_t scenario_id_size;
    int64_t current_time_index, sdc_track_index, num_frames;
} Decoded;

/* ---- the wire format ---------------------------------------------------------------- */

enum { OK = 0, DECLINE = 1, NO_MEMORY = -1 };
enum { VARINT = 0, FIXED64 = 1, LEN = 2, FIXED32 = 5 };

typedef struct {
    const uint8_t *p, *end;
} Cursor;

typedef struct {
    uint32_t number;
    int wire;
    uint64_t varint;              /* VARINT */
    const uint8_t *value, *stop;  /* FIXED64, FIXED32, LEN: the value's bytes */
} Field;

static int read_varint(Cursor *c, uint64_t *out) {
    uint64_t value = 0;
    for (int shift = 0; shift < 64; shift += 7) {
        if (c->p >= c->end) return DECLINE;
        uint8_t byte = *c->p++;
        if (shift == 63 && byte > 1) return DECLINE; /* past 64 bits */
        value |= (uint64_t)(byte & 0x7F) << shift;
        if (byte < 0x80) {
            *out = value;
            return OK;
        }
    }
    return DECLINE;
}

/* The next field of the message under ``c``: OK, DECLINE (malformed or a group), or 2 at
 * the end of the message. */
static int next_field(Cursor *c, Field *f) {
    if (c->p >= c->end) return 2;
    uint64_t key, size;
    if (read_varint(c, &key) != OK) return DECLINE;
    f->number = (uint32_t)(key >> 3);
    f->wire = (int)(key & 7);
    if (f->number == 0 || (key >> 3) > 0x1FFFFFFF) return DECLINE;
    switch (f->wire) {
    case VARINT:
        return read_varint(c, &f->varint);
    case FIXED64:
    case FIXED32:
        size = f->wire == FIXED64 ? 8 : 4;
        break;
    case LEN:
        if (read_varint(c, &size) != OK) return DECLINE;
        break;
    default: /* groups (3, 4) and the unassigned wire types */
        return DECLINE;
    }
    if (size > (uint64_t)(c->end - c->p)) return DECLINE;
    f->value = c->p;
    f->stop = c->p + size;
    c->p = f->stop;
    return OK;
}

static double fixed64_double(const Field *f) {
    double v;
    memcpy(&v, f->value, 8);
    return v;
}

static float fixed32_float(const Field *f) {
    float v;
    memcpy(&v, f->value, 4);
    return v;
}

#define TRY(expr)                         \
    do {                                  \
        int status_ = (expr);             \
        if (status_ != OK) return status_; \
    } while (0)
#define PUT(expr)                             \
    do {                                      \
        if ((expr) < 0) return NO_MEMORY;     \
    } while (0)
#define EXPECT(field, wire_type)                            \
    do {                                                    \
        if ((field).wire != (wire_type)) return DECLINE;    \
    } while (0)

static int32_t as_int32(uint64_t v) { return (int32_t)(uint32_t)v; }

/* An enum value protobuf keeps (proto2 enums are closed): 0 .. ``last``. */
static int enum_value(const Field *f, int last, int64_t *out) {
    if (f->wire != VARINT) return DECLINE;
    int32_t v = as_int32(f->varint);
    if (v < 0 || v > last) return DECLINE;
    *out = v;
    return OK;
}

/* A repeated integer field, packed or not: ``as32`` truncates each to int32. */
static int repeated_ints(const Field *f, Buf *b, int as32, int64_t *count) {
    if (f->wire == VARINT) {
        PUT(put_i64(b, as32 ? as_int32(f->varint) : (int64_t)f->varint));
        ++*count;
        return OK;
    }
    if (f->wire != LEN) return DECLINE;
    Cursor c = {f->value, f->stop};
    while (c.p < c.end) {
        uint64_t v;
        TRY(read_varint(&c, &v));
        PUT(put_i64(b, as32 ? as_int32(v) : (int64_t)v));
        ++*count;
    }
    return OK;
}

/* A message whose fields are all skipped (LaneNeighbor.boundaries), checked well formed. */
static int skip_message(const uint8_t *p, const uint8_t *end) {
    Cursor c = {p, end};
    Field f;
    int status;
    while ((status = next_field(&c, &f)) == OK) {
    }
    return status == 2 ? OK : DECLINE;
}

/* ---- the messages ------------------------------------------------------------------- */

static int map_point(const uint8_t *p, const uint8_t *end, Buf *b) {
    double xyz[3] = {0.0, 0.0, 0.0};
    Cursor c = {p, end};
    Field f;
    int status;
    while ((status = next_field(&c, &f)) == OK) {
        if (f.number >= 1 && f.number <= 3) {
            EXPECT(f, FIXED64);
            xyz[f.number - 1] = fixed64_double(&f);
        }
    }
    if (status != 2) return DECLINE;
    PUT(buf_put(b, xyz, sizeof xyz));
    return OK;
}

static int object_state(const uint8_t *p, const uint8_t *end, Decoded *d) {
    double xyz[3] = {0.0, 0.0, 0.0};
    float box[6] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
    uint8_t valid = 0;
    Cursor c = {p, end};
    Field f;
    int status;
    while ((status = next_field(&c, &f)) == OK) {
        if (f.number >= 2 && f.number <= 4) {
            EXPECT(f, FIXED64);
            xyz[f.number - 2] = fixed64_double(&f);
        } else if (f.number >= 5 && f.number <= 10) {
            EXPECT(f, FIXED32);
            box[f.number - 5] = fixed32_float(&f);
        } else if (f.number == 11) {
            EXPECT(f, VARINT);
            valid = f.varint != 0;
        }
    }
    if (status != 2) return DECLINE;
    PUT(buf_put(&d->out[STATE_XYZ], xyz, sizeof xyz));
    PUT(buf_put(&d->out[STATE_BOX], box, sizeof box));
    PUT(buf_put(&d->out[STATE_VALID], &valid, 1));
    return OK;
}

static int track(const uint8_t *p, const uint8_t *end, Decoded *d) {
    int64_t id = 0, type = 0, states = 0;
    Cursor c = {p, end};
    Field f;
    int status;
    while ((status = next_field(&c, &f)) == OK) {
        if (f.number == 1) {
            EXPECT(f, VARINT);
            id = as_int32(f.varint);
        } else if (f.number == 2) {
            TRY(enum_value(&f, 4, &type));
        } else if (f.number == 3) {
            EXPECT(f, LEN);
            TRY(object_state(f.value, f.stop, d));
            ++states;
        }
    }
    if (status != 2) return DECLINE;
    PUT(put_i64(&d->out[TRACK_IDS], id));
    PUT(put_i64(&d->out[TRACK_TYPES], type));
    PUT(put_i64(&d->out[TRACK_STATES], states));
    return OK;
}

static int lane_state(const uint8_t *p, const uint8_t *end, int64_t step, Decoded *d) {
    int64_t row[3] = {step, 0, 0};
    int stop_points = 0;
    Py_ssize_t before = d->out[SIGNAL_STOPS].size;
    Cursor c = {p, end};
    Field f;
    int status;
    while ((status = next_field(&c, &f)) == OK) {
        if (f.number == 1) {
            EXPECT(f, VARINT);
            row[1] = (int64_t)f.varint;
        } else if (f.number == 2) {
            TRY(enum_value(&f, 8, &row[2]));
        } else if (f.number == 3) {
            EXPECT(f, LEN);
            if (stop_points++) return DECLINE; /* a singular message twice: merged */
            TRY(map_point(f.value, f.stop, &d->out[SIGNAL_STOPS]));
        }
    }
    if (status != 2) return DECLINE;
    if (d->out[SIGNAL_STOPS].size == before) {
        double none[3] = {0.0, 0.0, 0.0};
        PUT(buf_put(&d->out[SIGNAL_STOPS], none, sizeof none));
    }
    PUT(buf_put(&d->out[SIGNAL_ROWS], row, sizeof row));
    return OK;
}

static int dynamic_map_state(const uint8_t *p, const uint8_t *end, Decoded *d) {
    Cursor c = {p, end};
    Field f;
    int status;
    while ((status = next_field(&c, &f)) == OK) {
        if (f.number == 1) {
            EXPECT(f, LEN);
            TRY(lane_state(f.value, f.stop, d->num_frames, d));
        }
    }
    if (status != 2) return DECLINE;
    d->num_frames++;
    return OK;
}

static int required_prediction(const uint8_t *p, const uint8_t *end, Decoded *d) {
    int64_t row[2] = {0, 0};
    Cursor c = {p, end};
    Field f;
    int status;
    while ((status = next_field(&c, &f)) == OK) {
        if (f.number == 1) {
            EXPECT(f, VARINT);
            row[0] = as_int32(f.varint);
        } else if (f.number == 2) {
            TRY(enum_value(&f, 2, &row[1]));
        }
    }
    if (status != 2) return DECLINE;
    PUT(buf_put(&d->out[PREDICT_ROWS], row, sizeof row));
    return OK;
}

/* LaneNeighbor (``width`` 5) or BoundarySegment (``width`` 4) as one row of integers. */
static int lane_link(const uint8_t *p, const uint8_t *end, int width, Buf *rows) {
    int64_t row[5] = {0, 0, 0, 0, 0};
    Cursor c = {p, end};
    Field f;
    int status;
    while ((status = next_field(&c, &f)) == OK) {
        if (width == 5 && f.number >= 1 && f.number <= 5) {
            /* feature_id is int64, the four indices int32 */
            EXPECT(f, VARINT);
            row[f.number - 1] = f.number == 1 ? (int64_t)f.varint : as_int32(f.varint);
        } else if (width == 5 && f.number == 6) {
            EXPECT(f, LEN);
            TRY(skip_message(f.value, f.stop));
        } else if (width == 4 && f.number >= 1 && f.number <= 3) {
            /* lane_start_index and lane_end_index are int32, boundary_feature_id int64 */
            EXPECT(f, VARINT);
            row[f.number - 1] = f.number == 3 ? (int64_t)f.varint : as_int32(f.varint);
        } else if (width == 4 && f.number == 4) {
            TRY(enum_value(&f, 8, &row[3]));
        }
    }
    if (status != 2) return DECLINE;
    PUT(buf_put(rows, row, (Py_ssize_t)(8 * width)));
    return OK;
}

/* The oneof member of a MapFeature: its own fields, and its points appended to POINTS. */
static int feature_data(uint32_t kind, const uint8_t *p, const uint8_t *end, Decoded *d,
                        int64_t *type, int64_t *points) {
    int64_t counts[6] = {0, 0, 0, 0, 0, 0}; /* entry, exit, left/right neighbours, bounds */
    int64_t sign_lanes = 0;
    double speed = 0.0;
    uint8_t interpolating = 0;
    int positions = 0;
    /* The field that holds the points: lane 8, road line / edge 2, polygons 1. */
    uint32_t points_field = kind == 3 ? 8 : (kind == 4 || kind == 5) ? 2 : 1;
    Cursor c = {p, end};
    Field f;
    int status;
    while ((status = next_field(&c, &f)) == OK) {
        if (kind != 7 && f.number == points_field) {
            EXPECT(f, LEN);
            TRY(map_point(f.value, f.stop, &d->out[POINTS]));
            ++*points;
        } else if (kind == 3) { /* LaneCenter */
            switch (f.number) {
            case 1:
                EXPECT(f, FIXED64);
                speed = fixed64_double(&f);
                break;
            case 2:
                TRY(enum_value(&f, 3, type));
                break;
            case 3:
                EXPECT(f, VARINT);
                interpolating = f.varint != 0;
                break;
            case 9:
                TRY(repeated_ints(&f, &d->out[LANE_ENTRY], 0, &counts[0]));
                break;
            case 10:
                TRY(repeated_ints(&f, &d->out[LANE_EXIT], 0, &counts[1]));
                break;
            case 11: /* left and right neighbours: LaneNeighbor rows of 5 */
            case 12:
            case 13: /* left and right boundaries: BoundarySegment rows of 4 */
            case 14: {
                static const int link_rows[4] = {LANE_LEFT_N, LANE_RIGHT_N, LANE_LEFT_B,
                                                 LANE_RIGHT_B};
                EXPECT(f, LEN);
                TRY(lane_link(f.value, f.stop, f.number <= 12 ? 5 : 4,
                              &d->out[link_rows[f.number - 11]]));
                ++counts[f.number - 9];
                break;
            }
            }
        } else if ((kind == 4 || kind == 5) && f.number == 1) { /* RoadLine, RoadEdge */
            TRY(enum_value(&f, kind == 4 ? 8 : 2, type));
        } else if (kind == 7) { /* StopSign: its lanes, and its position as its one point */
            if (f.number == 1) {
                TRY(repeated_ints(&f, &d->out[SIGN_LANES], 0, &sign_lanes));
            } else if (f.number == 2) {
                EXPECT(f, LEN);
                if (positions++) return DECLINE;
                TRY(map_point(f.value, f.stop, &d->out[POINTS]));
            }
        }
    }
    if (status != 2) return DECLINE;
    if (kind == 3) {
        PUT(put_f64(&d->out[LANE_SPEED], speed));
        PUT(buf_put(&d->out[LANE_INTERP], &interpolating, 1));
        static const int count_outputs[6] = {LANE_ENTRY_COUNT,   LANE_EXIT_COUNT,
                                             LANE_LEFT_N_COUNT,  LANE_RIGHT_N_COUNT,
                                             LANE_LEFT_B_COUNT,  LANE_RIGHT_B_COUNT};
        for (int k = 0; k < 6; k++) PUT(put_i64(&d->out[count_outputs[k]], counts[k]));
    } else if (kind == 7) {
        if (!positions) {
            double none[3] = {0.0, 0.0, 0.0};
            PUT(buf_put(&d->out[POINTS], none, sizeof none));
        }
        *points = 1;
        PUT(put_i64(&d->out[SIGN_LANE_COUNT], sign_lanes));
    }
    return OK;
}

static int map_feature(const uint8_t *p, const uint8_t *end, Decoded *d) {
    int64_t id = 0, type = 0, points = 0;
    uint32_t kind = 0;
    const uint8_t *data = NULL, *data_end = NULL;
    Cursor c = {p, end};
    Field f;
    int status;
    /* The id may follow the oneof member on the wire: find both before decoding. */
    while ((status = next_field(&c, &f)) == OK) {
        if (f.number == 1) {
            EXPECT(f, VARINT);
            id = (int64_t)f.varint;
        } else if (f.number == 3 || f.number == 4 || f.number == 5 ||
                   (f.number >= 7 && f.number <= 10)) {
            EXPECT(f, LEN);
            if (kind) return DECLINE; /* a second member: protobuf merges or switches */
            kind = f.number;
            data = f.value;
            data_end = f.stop;
        }
    }
    if (status != 2) return DECLINE;
    if (kind) TRY(feature_data(kind, data, data_end, d, &type, &points));
    PUT(put_i64(&d->out[FEATURE_IDS], id));
    PUT(put_i64(&d->out[FEATURE_KINDS], kind));
    PUT(put_i64(&d->out[FEATURE_TYPES], type));
    PUT(put_i64(&d->out[FEATURE_POINTS], points));
    return OK;
}

/* A length-delimited field holding one ``parse``-able message of the Scenario's. */
static int message_field(const Field *f, int (*parse)(const uint8_t *, const uint8_t *, Decoded *),
                         Decoded *d) {
    if (f->wire != LEN) return DECLINE;
    return parse(f->value, f->stop, d);
}

static int scenario(const uint8_t *p, const uint8_t *end, Decoded *d) {
    int64_t ignored = 0;
    Cursor c = {p, end};
    Field f;
    int status;
    while ((status = next_field(&c, &f)) == OK) {
        switch (f.number) {
        case 1: /* timestamps_seconds: repeated double, packed or not */
            if (f.wire == FIXED64) {
                PUT(buf_put(&d->out[TIMESTAMPS], f.value, 8));
            } else {
                EXPECT(f, LEN);
                if ((f.stop - f.value) % 8) return DECLINE;
                PUT(buf_put(&d->out[TIMESTAMPS], f.value, f.stop - f.value));
            }
            break;
        case 2:
            TRY(message_field(&f, track, d));
            break;
        case 4:
            TRY(repeated_ints(&f, &d->out[INTEREST], 1, &ignored));
            break;
        case 5:
            EXPECT(f, LEN);
            d->scenario_id = (const char *)f.value;
            d->scenario_id_size = f.stop - f.value;
            break;
        case 6:
            EXPECT(f, VARINT);
            d->sdc_track_index = as_int32(f.varint);
            break;
        case 7:
            TRY(message_field(&f, dynamic_map_state, d));
            break;
        case 8:
            TRY(message_field(&f, map_feature, d));
            break;
        case 10:
            EXPECT(f, VARINT);
            d->current_time_index = as_int32(f.varint);
            break;
        case 11:
            TRY(message_field(&f, required_prediction, d));
            break;
        case 12: /* compressed lidar and camera tokens: not read here, left to protobuf */
        case 13:
            return DECLINE;
        }
    }
    return status == 2 ? OK : DECLINE;
}

/* ---- Python ------------------------------------------------------------------------- */

static void release(Decoded *d) {
    for (int k = 0; k < NUM_OUTPUTS; k++) free(d->out[k].data);
}

static PyObject *decode(PyObject *module, PyObject *arg) {
    (void)module;
    Py_buffer view;
    if (PyObject_GetBuffer(arg, &view, PyBUF_SIMPLE) < 0) return NULL;
    Decoded d;
    memset(&d, 0, sizeof d);
    d.scenario_id = "";
    const uint8_t *start = (const uint8_t *)view.buf;
    int status = scenario(start, start + view.len, &d);
    PyObject *result = NULL;
    if (status == NO_MEMORY) {
        PyErr_NoMemory();
    } else if (status == DECLINE) {
        result = Py_NewRef(Py_None);
    } else {
        /* (scenario_id bytes, current_time_index, sdc_track_index, num_frames, outputs...) */
        result = PyTuple_New(4 + NUM_OUTPUTS);
        if (result != NULL) {
            PyTuple_SET_ITEM(result, 0,
                             PyBytes_FromStringAndSize(d.scenario_id, d.scenario_id_size));
            PyTuple_SET_ITEM(result, 1, PyLong_FromLongLong(d.current_time_index));
            PyTuple_SET_ITEM(result, 2, PyLong_FromLongLong(d.sdc_track_index));
            PyTuple_SET_ITEM(result, 3, PyLong_FromLongLong(d.num_frames));
            for (int k = 0; k < NUM_OUTPUTS; k++) {
                /* bytearray: numpy views of it are writable, as the arrays downstream expect */
                PyTuple_SET_ITEM(result, 4 + k,
                                 PyByteArray_FromStringAndSize(d.out[k].data, d.out[k].size));
            }
            for (int k = 0; k < 4 + NUM_OUTPUTS; k++) {
                if (PyTuple_GET_ITEM(result, k) == NULL) {
                    Py_CLEAR(result);
                    break;
                }
            }
        }
    }
    release(&d);
    PyBuffer_Release(&view);
    return result;
}

static PyMethodDef methods[] = {
    {"decode", decode, METH_O,
     "decode(data) -> tuple | None: a serialized Scenario's fields as flat buffers, or None "
     "where the bytes are not the plain encoding protobuf writes (read those with protobuf)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {
    PyModuleDef_HEAD_INIT, "_scenario_wire",
    "A compiled one-pass reader of serialized Scenario protos (see womd_tools.scenario.decode).",
    -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__scenario_wire(void) { return PyModule_Create(&module_def); }
