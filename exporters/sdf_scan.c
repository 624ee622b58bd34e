/* One streaming pass over an SDF document (libxml2's SAX2 parser) that hands Python
 * the numbers and names the SDF reader needs, without an element tree or a Python
 * object per element. It covers the common shape of a model; on anything else (a
 * feature it does not read, a number it does not take, any parser message) it
 * declines with None and the element reader in sdf.py reads the file, so every
 * message about a bad file comes from one place.
 *
 * scan(data, Pose, IDENTITY, meta namespace) gives (model_name, meta_text, links, joints), where
 *   link      = (name, pose, relative_to, inertial, visuals, collisions)
 *   inertial  = (pose, mass, (ixx, iyy, izz, ixy, ixz, iyz))
 *   visual    = (name, pose, geometry, material), material = None | (diffuse, ambient),
 *               each colour a tuple of any count or None where empty
 *   collision = (name, pose, geometry, friction), friction a number or None
 *   geometry  = ("mesh", uri, scale3) | ("box", size3) | ("sphere", radius)
 *             | ("cylinder" | "capsule", radius, length)
 *   joint     = (name, type, parent, child, pose, relative_to, axis)
 *   axis      = (xyz3, expressed_in, use_parent_model_frame, (lower, upper, effort,
 *               velocity), (damping, spring_stiffness, spring_reference, friction))
 * A pose is a Pose as Pose.from_rpy makes it, IDENTITY where its element is missing.
 * A number missing or empty has the reader's default, except the mass (None: the
 * reader's default depends on the question), a vector is None where missing; names
 * and texts are str ("" where missing), a name attribute None where missing. Only
 * the first child of each tag counts, as lxml's find gives it. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <libxml/parser.h>
#include <libxml/SAX2.h>
#include <libxml/parserInternals.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define MAX_DEPTH 300

enum role {
    R_IGNORE, R_ROOT, R_MODEL, R_META,
    R_LINK, R_POSE, R_INERTIAL, R_MASS, R_INERTIA, R_NUMBER,
    R_VISUAL, R_COLLISION, R_GEOMETRY, R_SHAPE, R_TEXT, R_VECTOR,
    R_JOINT, R_AXIS, R_LIMIT, R_DYNAMICS, R_MATERIAL, R_COLOUR, R_SURFACE, R_FRICTION, R_ODE, R_BULLET
};

/* Where a captured value goes (the slot of the element being read). */
enum slot {
    S_NONE,
    S_LINK_POSE, S_INERTIAL_POSE, S_VC_POSE, S_JOINT_POSE,
    S_MASS, S_INERTIA0, /* .. S_INERTIA0 + 5 */
    S_SHAPE_A = S_INERTIA0 + 6, S_SHAPE_B, S_URI, S_SCALE, S_SIZE,
    S_PARENT, S_CHILD, S_XYZ, S_UPMF,
    S_LIMIT0, /* .. + 3 */
    S_DYN0 = S_LIMIT0 + 4, /* .. + 3 */
    S_DIFFUSE = S_DYN0 + 4, S_AMBIENT, S_MU, S_BULLET_FRICTION
};

typedef struct {
    enum role role;
    enum slot slot;
    unsigned long long seen;   /* tags met among the children (bit = tag id), for first-of-tag */
} frame;

typedef struct {
    xmlParserCtxtPtr ctxt;
    int declined;
    int depth;
    frame stack[MAX_DEPTH];
    int models;
    /* text of the element being captured */
    char *text;
    size_t len, cap;
    int capturing;
    /* results */
    PyObject *model_name, *meta, *links, *joints;
    /* the link being read */
    PyObject *l_name, *l_pose, *l_rel, *l_inertial, *l_visuals, *l_collisions;
    PyObject *i_pose;
    double i_mass, i_inertia[6];
    int has_inertial;
    /* the visual or collision being read */
    int vc_collision;
    PyObject *vc_name, *vc_pose, *vc_geom, *vc_diffuse, *vc_ambient;
    int has_material;
    /* a collision's friction, as _Reader.collision_friction finds it: the first
     * surface/friction, in it the first ode/mu, else the first bullet/friction */
    int friction_seen, has_mu, has_bullet;
    double mu, bullet;
    /* the shape being read */
    int shape_kind; /* 1 mesh, 2 box, 3 sphere, 4 cylinder, 5 capsule */
    double sh_a, sh_b;
    PyObject *sh_uri, *sh_vec;
    /* the joint being read */
    PyObject *j_name, *j_type, *j_parent, *j_child, *j_pose, *j_rel, *j_xyz, *j_expressed, *j_upmf;
    int has_axis;
    double j_limit[4], j_dyn[4];
} state;

static const char *META_NAMESPACE;  /* of the scan2sim metadata element (meta.NAMESPACE) */

#define STATE(ctx) ((state *)((xmlParserCtxtPtr)(ctx))->_private)

static void decline(state *s) {
    if (!s->declined) {
        s->declined = 1;
        xmlStopParser(s->ctxt);
    }
}

static void clear(PyObject **p) { Py_CLEAR(*p); }

static void set(PyObject **p, PyObject *v) {
    Py_XDECREF(*p);
    *p = v;
}

static int is(const xmlChar *a, const char *b) { return strcmp((const char *)a, b) == 0; }

static const double POW10[] = {1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11,
                                1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

/* A number as Python's float() reads it, for the plain decimal forms only (no
 * underscores, inf, nan or hex: those decline); surrounding ASCII whitespace ok.
 * Up to 15 significant digits and a decimal exponent within 22 the result is one
 * exactly rounded product or quotient of exact doubles (Clinger's fast path);
 * otherwise strtod, which rounds exactly too. */
static int strict_number(const char *p, const char *end, double *out) {
    while (p < end && (*p == ' ' || *p == '\t' || *p == '\n' || *p == '\r')) p++;
    while (end > p && (end[-1] == ' ' || end[-1] == '\t' || end[-1] == '\n' || end[-1] == '\r')) end--;
    if (p == end) return 0;
    const char *q = p;
    int negative = *q == '-';
    if (*q == '+' || *q == '-') q++;
    unsigned long long m = 0;
    int digits = 0, significant = 0, e10 = 0;
    for (; q < end && *q >= '0' && *q <= '9'; q++, digits++) {
        if (m == 0 && *q == '0') continue;
        if (significant < 19) { m = m * 10 + (unsigned)(*q - '0'); significant++; }
        else { significant++; e10++; }
    }
    if (q < end && *q == '.') {
        for (q++; q < end && *q >= '0' && *q <= '9'; q++, digits++) {
            if (m == 0 && *q == '0') { e10--; continue; }
            if (significant < 19) { m = m * 10 + (unsigned)(*q - '0'); significant++; e10--; }
            else significant++;
        }
    }
    if (!digits) return 0;
    if (q < end && (*q == 'e' || *q == 'E')) {
        q++;
        int eneg = 0, e = 0, edigits = 0;
        if (q < end && (*q == '+' || *q == '-')) eneg = *q++ == '-';
        for (; q < end && *q >= '0' && *q <= '9'; q++, edigits++)
            if (e < 100000) e = e * 10 + (*q - '0');
        if (!edigits) return 0;
        e10 += eneg ? -e : e;
    }
    if (q != end) return 0;
    if (m == 0) { *out = negative ? -0.0 : 0.0; return 1; }
    if (significant <= 15 && e10 >= -22 && e10 <= 22) {
        double v = (double)m;
        v = e10 >= 0 ? v * POW10[e10] : v / POW10[-e10];
        *out = negative ? -v : v;
        return 1;
    }
    char buf[128];
    size_t n = (size_t)(end - p);
    if (n >= sizeof buf) return 0;
    memcpy(buf, p, n);
    buf[n] = 0;
    char *stop;
    double v = strtod(buf, &stop);
    if (*stop || !isfinite(v)) return 0;
    *out = v;
    return 1;
}

static int is_space(char c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r'; }

/* The captured text as one number: NAN where empty (the reader's default applies);
 * 0 where it is not a finite number (decline). */
static int text_number(state *s, double *out) {
    const char *p = s->text, *end = s->text + s->len;
    while (p < end && is_space(*p)) p++;
    if (p == end) { *out = NAN; return 1; }
    return strict_number(p, end, out);
}

/* The captured text's finite numbers into v (at most `most`): how many, or -1 to decline. */
static int parse_vector(state *s, double *v, int most) {
    int k = 0;
    const char *p = s->text, *end = s->text + s->len;
    for (;;) {
        while (p < end && is_space(*p)) p++;
        if (p == end) break;
        const char *q = p;
        while (q < end && !is_space(*q)) q++;
        if (k == most || !strict_number(p, q, &v[k])) return -1;
        k++;
        p = q;
    }
    return k;
}

/* The captured text as exactly `n` finite numbers (n < 0: up to 16, any count), as a
 * tuple; NULL to decline. */
static PyObject *text_vector(state *s, int n) {
    double v[16];
    int k = parse_vector(s, v, n < 0 ? 16 : n);
    if (k < 0 || (n >= 0 && k != n)) return NULL;
    PyObject *t = PyTuple_New(k);
    if (!t) return NULL;
    for (int i = 0; i < k; i++) PyTuple_SET_ITEM(t, i, PyFloat_FromDouble(v[i]));
    return t;
}

/* A colour's numbers, any count, or None where the text is empty. */
static int store_colour(state *s, enum slot slot) {
    const char *p = s->text, *end = s->text + s->len;
    while (p < end && is_space(*p)) p++;
    PyObject *v;
    if (p == end) {
        Py_INCREF(Py_None);
        v = Py_None;
    } else if (!(v = text_vector(s, -1))) {
        return 0;
    }
    set(slot == S_DIFFUSE ? &s->vc_diffuse : &s->vc_ambient, v);
    return 1;
}

/* The captured text stripped of ASCII whitespace, as str; NULL to decline where an
 * end is not ASCII (Python's strip would also take Unicode spaces). */
static PyObject *text_string(state *s) {
    const char *p = s->text, *end = s->text + s->len;
    while (p < end && is_space(*p)) p++;
    while (end > p && is_space(end[-1])) end--;
    if (p < end && (((unsigned char)p[0]) >= 0x80 || ((unsigned char)end[-1]) >= 0x80)) return NULL;
    return PyUnicode_DecodeUTF8(p, end - p, "strict");
}

static PyObject *number_or_none(double v) {
    if (isnan(v)) Py_RETURN_NONE;
    return PyFloat_FromDouble(v);
}

static PyObject *numbers(const double *v, int n) {
    PyObject *t = PyTuple_New(n);
    if (!t) return NULL;
    for (int i = 0; i < n; i++) PyTuple_SET_ITEM(t, i, PyFloat_FromDouble(v[i]));
    return t;
}

static PyObject *IDENTITY;

static PyObject *pose_or_identity(PyObject *o) {
    PyObject *p = o ? o : IDENTITY;
    Py_INCREF(p);
    return p;
}

static PyObject *none_if_null(PyObject *o) {
    if (o) { Py_INCREF(o); return o; }
    Py_RETURN_NONE;
}

static PyObject *empty_if_null(PyObject *o) {
    if (o) { Py_INCREF(o); return o; }
    return PyUnicode_FromStringAndSize("", 0);
}

/* The value of attribute `name` (no namespace) as str, or NULL. */
static PyObject *attribute(int n, const xmlChar **attrs, const char *name) {
    for (int i = 0; i < n; i++) {
        const xmlChar **a = attrs + 5 * i;  /* localname, prefix, URI, value, end */
        if (a[2] == NULL && is(a[0], name))
            return PyUnicode_DecodeUTF8((const char *)a[3], a[4] - a[3], "strict");
    }
    return NULL;
}

/* Attributes other than those allowed: the reader reads them (pose rotation formats)
 * or fails on them. */
static int only_attributes(int n, const xmlChar **attrs, const char *allowed) {
    for (int i = 0; i < n; i++) {
        const xmlChar **a = attrs + 5 * i;
        if (a[2] != NULL || !allowed || !is(a[0], allowed)) return 0;
    }
    return 1;
}

enum tag {
    T_OTHER,
    T_SDF,
    T_WORLD,
    T_MODEL,
    T_INCLUDE,
    T_LINK,
    T_JOINT,
    T_META,
    T_POSE,
    T_INERTIAL,
    T_MASS,
    T_INERTIA,
    T_IXX,
    T_IYY,
    T_IZZ,
    T_IXY,
    T_IXZ,
    T_IYZ,
    T_VISUAL,
    T_COLLISION,
    T_GEOMETRY,
    T_MATERIAL,
    T_SURFACE,
    T_MESH,
    T_BOX,
    T_SPHERE,
    T_CYLINDER,
    T_CAPSULE,
    T_SUBMESH,
    T_URI,
    T_SCALE,
    T_SIZE,
    T_RADIUS,
    T_LENGTH,
    T_PARENT,
    T_CHILD,
    T_AXIS,
    T_XYZ,
    T_USE_PARENT_MODEL_FRAME,
    T_LIMIT,
    T_LOWER,
    T_UPPER,
    T_EFFORT,
    T_VELOCITY,
    T_DYNAMICS,
    T_DAMPING,
    T_SPRING_STIFFNESS,
    T_SPRING_REFERENCE,
    T_FRICTION,
    T_DIFFUSE,
    T_AMBIENT,
    T_ODE,
    T_BULLET,
    T_MU,
};

static const char *TAGS[] = {
    "",
    "sdf",
    "world",
    "model",
    "include",
    "link",
    "joint",
    "meta",
    "pose",
    "inertial",
    "mass",
    "inertia",
    "ixx",
    "iyy",
    "izz",
    "ixy",
    "ixz",
    "iyz",
    "visual",
    "collision",
    "geometry",
    "material",
    "surface",
    "mesh",
    "box",
    "sphere",
    "cylinder",
    "capsule",
    "submesh",
    "uri",
    "scale",
    "size",
    "radius",
    "length",
    "parent",
    "child",
    "axis",
    "xyz",
    "use_parent_model_frame",
    "limit",
    "lower",
    "upper",
    "effort",
    "velocity",
    "dynamics",
    "damping",
    "spring_stiffness",
    "spring_reference",
    "friction",
    "diffuse",
    "ambient",
    "ode",
    "bullet",
    "mu",
};

/* The tag's id, by its length and first letter before any string comparison (this
 * runs once per element). */
#define N_TAGS ((int)(sizeof TAGS / sizeof *TAGS))
#define LONGEST 24
static unsigned char BY_LENGTH[LONGEST + 1][N_TAGS];  /* the tags of each length, T_OTHER-ended */

static enum tag tag_of(const xmlChar *name) {
    size_t n = strlen((const char *)name);
    if (n > LONGEST) return T_OTHER;
    for (const unsigned char *t = BY_LENGTH[n]; *t; t++)
        if (TAGS[*t][0] == (char)name[0] && memcmp(TAGS[*t], name, n) == 0) return (enum tag)*t;
    return T_OTHER;
}

/* First of its tag among the parent's children, as lxml's find gives it? */
static int first_of(frame *parent, enum tag t) {
    unsigned long long b = 1ull << t;
    if (parent->seen & b) return 0;
    parent->seen |= b;
    return 1;
}

static void push(state *s, enum role role, enum slot slot) {
    if (s->depth + 1 >= MAX_DEPTH) { decline(s); return; }
    s->depth++;
    s->stack[s->depth].role = role;
    s->stack[s->depth].slot = slot;
    s->stack[s->depth].seen = 0;
    if (role == R_NUMBER || role == R_TEXT || role == R_VECTOR || role == R_POSE || role == R_META || role == R_COLOUR) {
        s->capturing = 1;
        s->len = 0;
    }
}

static void reset_link(state *s) {
    clear(&s->l_name); clear(&s->l_pose); clear(&s->l_rel); clear(&s->l_inertial);
    clear(&s->l_visuals); clear(&s->l_collisions); clear(&s->i_pose);
    s->has_inertial = 0;
}

static void reset_vc(state *s) {
    clear(&s->vc_name); clear(&s->vc_pose); clear(&s->vc_geom); clear(&s->vc_diffuse); clear(&s->vc_ambient);
    s->has_material = s->friction_seen = s->has_mu = s->has_bullet = 0;
}

static void reset_joint(state *s) {
    clear(&s->j_name); clear(&s->j_type); clear(&s->j_parent); clear(&s->j_child); clear(&s->j_pose);
    clear(&s->j_rel); clear(&s->j_xyz); clear(&s->j_expressed); clear(&s->j_upmf);
    s->has_axis = 0;
    static const double limit[4] = {-1e16, 1e16, -1.0, -1.0};  /* sdf.py's _LIMIT and _DYNAMICS */
    for (int i = 0; i < 4; i++) {
        s->j_limit[i] = limit[i];
        s->j_dyn[i] = 0.0;
    }
}

/* A link's or joint's pose: its frame (relative_to) kept, any other attribute declined. */
static void placed_pose(state *s, int nattrs, const xmlChar **attrs, PyObject **rel, enum slot slot) {
    if (!only_attributes(nattrs, attrs, "relative_to")) {
        decline(s);
        return;
    }
    set(rel, attribute(nattrs, attrs, "relative_to"));
    push(s, R_POSE, slot);
}

static const enum tag INERTIA[] = {T_IXX, T_IYY, T_IZZ, T_IXY, T_IXZ, T_IYZ};
static const enum tag LIMIT[] = {T_LOWER, T_UPPER, T_EFFORT, T_VELOCITY};
static const enum tag DYNAMICS[] = {T_DAMPING, T_SPRING_STIFFNESS, T_SPRING_REFERENCE, T_FRICTION};

static enum slot number_slot(const enum tag *tags, int n, enum tag t, enum slot first) {
    for (int i = 0; i < n; i++)
        if (t == tags[i]) return (enum slot)(first + i);
    return S_NONE;
}

static void start(void *ctx, const xmlChar *local, const xmlChar *prefix, const xmlChar *uri, int nns,
                  const xmlChar **ns, int nattrs, int ndefaulted, const xmlChar **attrs) {
    (void)prefix; (void)nns; (void)ns; (void)ndefaulted;
    state *s = STATE(ctx);
    if (s->declined) return;
    if (s->capturing) { decline(s); return; }  /* an element inside a value: the element reader reads it */
    enum tag t = tag_of(local);
    if (s->depth < 0) {
        if (uri || t != T_SDF) { decline(s); return; }
        push(s, R_ROOT, S_NONE);
        return;
    }
    frame *p = &s->stack[s->depth];
    if (p->role == R_IGNORE) { push(s, R_IGNORE, S_NONE); return; }
    if (uri) {  /* another vocabulary's element: ignored, as lxml's un-namespaced find ignores it */
        if (p->role == R_MODEL && t == T_META && strcmp((const char *)uri, META_NAMESPACE) == 0 && first_of(p, T_META)) {
            push(s, R_META, S_NONE);
            return;
        }
        if (p->role == R_GEOMETRY && !(p->seen & 1ull)) { decline(s); return; }  /* a shape read by its local name */
        if (p->role == R_MODEL || p->role == R_LINK || p->role == R_JOINT) { decline(s); return; }  /* kept */
        push(s, R_IGNORE, S_NONE);
        return;
    }
    switch (p->role) {
    case R_ROOT:
        if (t == T_WORLD) { decline(s); return; }
        if (t == T_MODEL) {
            if (++s->models > 1) { decline(s); return; }
            set(&s->model_name, attribute(nattrs, attrs, "name"));
            push(s, R_MODEL, S_NONE);
            return;
        }
        break;
    case R_MODEL:
        if (t == T_MODEL || t == T_INCLUDE) { decline(s); return; }
        if (t == T_LINK) {
            reset_link(s);
            s->l_name = attribute(nattrs, attrs, "name");
            if (!s->l_name || PyUnicode_GET_LENGTH(s->l_name) == 0) { decline(s); return; }
            s->l_visuals = PyList_New(0);
            s->l_collisions = PyList_New(0);
            push(s, R_LINK, S_NONE);
            return;
        }
        if (t == T_JOINT) {
            reset_joint(s);
            s->j_name = attribute(nattrs, attrs, "name");
            s->j_type = attribute(nattrs, attrs, "type");
            if (!s->j_name || PyUnicode_GET_LENGTH(s->j_name) == 0) { decline(s); return; }
            push(s, R_JOINT, S_NONE);
            return;
        }
        if (t != T_POSE) { decline(s); return; }  /* kept by the element reader (kept.py) */
        break;
    case R_LINK:
        if (t == T_POSE && first_of(p, t)) { placed_pose(s, nattrs, attrs, &s->l_rel, S_LINK_POSE); return; }
        if (t == T_INERTIAL && first_of(p, t)) {
            s->has_inertial = 1;
            s->i_mass = NAN;
            for (int i = 0; i < 6; i++) s->i_inertia[i] = i < 3 ? 1.0 : 0.0;  /* sdf.py's _INERTIA */
            clear(&s->i_pose);
            push(s, R_INERTIAL, S_NONE);
            return;
        }
        if (t == T_VISUAL || t == T_COLLISION) {
            reset_vc(s);
            s->vc_collision = t == T_COLLISION;
            s->vc_name = attribute(nattrs, attrs, "name");
            push(s, s->vc_collision ? R_COLLISION : R_VISUAL, S_NONE);
            return;
        }
        if (t != T_POSE && t != T_INERTIAL) { decline(s); return; }  /* kept */
        break;
    case R_INERTIAL:
        if (t == T_POSE && first_of(p, t)) {
            if (!only_attributes(nattrs, attrs, NULL)) { decline(s); return; }  /* relative_to: refused there */
            push(s, R_POSE, S_INERTIAL_POSE);
            return;
        }
        if (t == T_MASS && first_of(p, t)) { push(s, R_NUMBER, S_MASS); return; }
        if (t == T_INERTIA && first_of(p, t)) { push(s, R_INERTIA, S_NONE); return; }
        break;
    case R_INERTIA: {
        enum slot sl = number_slot(INERTIA, 6, t, S_INERTIA0);
        if (sl != S_NONE && first_of(p, t)) { push(s, R_NUMBER, sl); return; }
        break;
    }
    case R_VISUAL:
    case R_COLLISION:
        if (p->role == R_COLLISION && t == T_SURFACE) { push(s, R_SURFACE, S_NONE); return; }  /* every one */
        if (p->role == R_VISUAL && t == T_MATERIAL && first_of(p, t)) {
            s->has_material = 1;
            push(s, R_MATERIAL, S_NONE);
            return;
        }
        if (t == T_POSE && first_of(p, t)) {
            if (!only_attributes(nattrs, attrs, "relative_to")) { decline(s); return; }  /* ignored there */
            push(s, R_POSE, S_VC_POSE);
            return;
        }
        if (t == T_GEOMETRY && first_of(p, t)) { push(s, R_GEOMETRY, S_NONE); return; }
        break;
    case R_GEOMETRY:
        if (p->seen & 1ull) break;  /* only the first shape counts */
        p->seen |= 1ull;
        s->shape_kind = t == T_MESH ? 1 : t == T_BOX ? 2 : t == T_SPHERE ? 3 : t == T_CYLINDER ? 4
                        : t == T_CAPSULE ? 5 : 0;
        if (!s->shape_kind) { decline(s); return; }
        s->sh_a = s->sh_b = 1.0;  /* SDF's radius and length */
        clear(&s->sh_uri); clear(&s->sh_vec);
        push(s, R_SHAPE, S_NONE);
        return;
    case R_SHAPE:
        if (t == T_SUBMESH && s->shape_kind == 1) { decline(s); return; }
        if (t == T_OTHER || !first_of(p, t)) break;
        if (s->shape_kind == 1 && t == T_URI) { push(s, R_TEXT, S_URI); return; }
        if (s->shape_kind == 1 && t == T_SCALE) { push(s, R_VECTOR, S_SCALE); return; }
        if (s->shape_kind == 2 && t == T_SIZE) { push(s, R_VECTOR, S_SIZE); return; }
        if (s->shape_kind >= 3 && t == T_RADIUS) { push(s, R_NUMBER, S_SHAPE_A); return; }
        if (s->shape_kind >= 4 && t == T_LENGTH) { push(s, R_NUMBER, S_SHAPE_B); return; }
        break;
    case R_JOINT:
        if (t == T_PARENT && first_of(p, t)) { push(s, R_TEXT, S_PARENT); return; }
        if (t == T_CHILD && first_of(p, t)) { push(s, R_TEXT, S_CHILD); return; }
        if (t == T_POSE && first_of(p, t)) { placed_pose(s, nattrs, attrs, &s->j_rel, S_JOINT_POSE); return; }
        if (t == T_AXIS && first_of(p, t)) {
            s->has_axis = 1;
            push(s, R_AXIS, S_NONE);
            return;
        }
        if (t != T_PARENT && t != T_CHILD && t != T_POSE && t != T_AXIS) { decline(s); return; }  /* kept */
        break;
    case R_AXIS:
        if (t == T_XYZ && first_of(p, t)) {
            set(&s->j_expressed, attribute(nattrs, attrs, "expressed_in"));
            push(s, R_VECTOR, S_XYZ);
            return;
        }
        if (t == T_USE_PARENT_MODEL_FRAME && first_of(p, t)) { push(s, R_TEXT, S_UPMF); return; }
        if (t == T_LIMIT && first_of(p, t)) { push(s, R_LIMIT, S_NONE); return; }
        if (t == T_DYNAMICS && first_of(p, t)) { push(s, R_DYNAMICS, S_NONE); return; }
        break;
    case R_SURFACE:
        if (t == T_FRICTION && !s->friction_seen) {  /* the first in any surface */
            s->friction_seen = 1;
            push(s, R_FRICTION, S_NONE);
            return;
        }
        if (t != T_FRICTION) { decline(s); return; }  /* contact properties: the element reader's */
        break;
    case R_FRICTION:
        if (t == T_ODE) { push(s, R_ODE, S_NONE); return; }
        if (t == T_BULLET) { push(s, R_BULLET, S_NONE); return; }
        decline(s);  /* torsional friction */
        return;
    case R_ODE:
        if (t == T_MU && !s->has_mu) { s->has_mu = 1; push(s, R_NUMBER, S_MU); return; }
        break;
    case R_BULLET:
        if (t == T_FRICTION && !s->has_bullet) { s->has_bullet = 1; push(s, R_NUMBER, S_BULLET_FRICTION); return; }
        if (t != T_FRICTION) { decline(s); return; }  /* rolling friction and the rest */
        break;
    case R_MATERIAL:
        if ((t == T_DIFFUSE || t == T_AMBIENT) && first_of(p, t)) {
            push(s, R_COLOUR, t == T_DIFFUSE ? S_DIFFUSE : S_AMBIENT);
            return;
        }
        break;
    case R_LIMIT:
    case R_DYNAMICS: {
        enum slot sl = p->role == R_LIMIT ? number_slot(LIMIT, 4, t, S_LIMIT0) : number_slot(DYNAMICS, 4, t, S_DYN0);
        if (sl != S_NONE && first_of(p, t)) { push(s, R_NUMBER, sl); return; }
        break;
    }
    default:
        break;
    }
    push(s, R_IGNORE, S_NONE);
}

/* The Pose that transforms.Pose.from_rpy gives for x y z roll pitch yaw, built as
 * its _made and __post_init__ build it (the same floating-point operations in the
 * same order; no contraction into fused multiply-adds), attributes set past the
 * frozen dataclass's __setattr__ as object.__setattr__ sets them. */
static PyObject *POSE, *IDENTITY_QUAT, *NAME_XYZ, *NAME_QUAT;

static PyObject *pose_object(const double *v) {
    PyObject *xyz = Py_BuildValue("(ddd)", v[0], v[1], v[2]), *quat;
    if (!xyz) return NULL;
    double r = v[3], p = v[4], y = v[5];
    if (r == 0.0 && p == 0.0 && y == 0.0) {
        Py_INCREF(IDENTITY_QUAT);
        quat = IDENTITY_QUAT;
    } else {
        double cr = cos(r / 2), sr = sin(r / 2), cp = cos(p / 2), sp = sin(p / 2), cy = cos(y / 2), sy = sin(y / 2);
        double w = cr * cp * cy + sr * sp * sy, x = sr * cp * cy - cr * sp * sy;
        double yy = cr * sp * cy + sr * cp * sy, z = cr * cp * sy - sr * sp * cy;
        double n = sqrt(w * w + x * x + yy * yy + z * z);
        if (!isfinite(n) || n == 0) { Py_DECREF(xyz); return NULL; }
        if (w < 0) n = -n;
        quat = Py_BuildValue("(dddd)", w / n, x / n, yy / n, z / n);
        if (!quat) { Py_DECREF(xyz); return NULL; }
    }
    PyObject *pose = ((PyTypeObject *)POSE)->tp_alloc((PyTypeObject *)POSE, 0);
    if (!pose || PyObject_GenericSetAttr(pose, NAME_XYZ, xyz) < 0 || PyObject_GenericSetAttr(pose, NAME_QUAT, quat) < 0) {
        Py_XDECREF(pose);
        pose = NULL;
    }
    Py_DECREF(xyz);
    Py_DECREF(quat);
    return pose;
}

static int store_pose(state *s, enum slot slot) {
    double v[6];
    if (parse_vector(s, v, 6) != 6) return 0;
    PyObject *pose = pose_object(v);
    if (!pose) return 0;
    PyObject **to = slot == S_LINK_POSE ? &s->l_pose : slot == S_INERTIAL_POSE ? &s->i_pose
                    : slot == S_VC_POSE ? &s->vc_pose : &s->j_pose;
    set(to, pose);
    return 1;
}

/* A number into its slot; an empty text leaves the slot's default (the reader's). */
static int store_number(state *s, enum slot slot) {
    double v;
    if (!text_number(s, &v)) return 0;
    if (slot == S_MU) s->mu = v;  /* NAN where empty: no friction given */
    else if (slot == S_BULLET_FRICTION) s->bullet = v;
    if (isnan(v)) return 1;
    if (slot == S_MASS) s->i_mass = v;
    else if (slot >= S_INERTIA0 && slot < S_INERTIA0 + 6) s->i_inertia[slot - S_INERTIA0] = v;
    else if (slot == S_SHAPE_A) s->sh_a = v;
    else if (slot == S_SHAPE_B) s->sh_b = v;
    else if (slot >= S_LIMIT0 && slot < S_LIMIT0 + 4) s->j_limit[slot - S_LIMIT0] = v;
    else if (slot >= S_DYN0 && slot < S_DYN0 + 4) s->j_dyn[slot - S_DYN0] = v;
    return 1;
}

static PyObject *shape_tuple(state *s) {
    static const char *names[] = {"", "mesh", "box", "sphere", "cylinder", "capsule"};
    const char *kind = names[s->shape_kind];
    if (s->shape_kind == 1)
        return Py_BuildValue("(sNN)", kind, empty_if_null(s->sh_uri), none_if_null(s->sh_vec));
    if (s->shape_kind == 2) {
        if (!s->sh_vec) return NULL;  /* a box without a size: the element reader says so */
        return Py_BuildValue("(sO)", kind, s->sh_vec);
    }
    if (s->shape_kind == 3) return Py_BuildValue("(sd)", kind, s->sh_a);
    return Py_BuildValue("(sdd)", kind, s->sh_a, s->sh_b);
}

static void end(void *ctx, const xmlChar *local, const xmlChar *prefix, const xmlChar *uri) {
    (void)local; (void)prefix; (void)uri;
    state *s = STATE(ctx);
    if (s->declined) return;
    frame *f = &s->stack[s->depth];
    int ok = 1;
    switch (f->role) {
    case R_POSE: ok = store_pose(s, f->slot); break;
    case R_COLOUR: ok = store_colour(s, f->slot); break;
    case R_NUMBER: ok = store_number(s, f->slot); break;
    case R_VECTOR: {
        PyObject *v = text_vector(s, 3);
        if (!v) { ok = 0; break; }
        if (f->slot == S_XYZ) set(&s->j_xyz, v);
        else set(&s->sh_vec, v);
        break;
    }
    case R_TEXT: {
        PyObject *v = text_string(s);
        if (!v) { ok = 0; break; }
        if (f->slot == S_URI) set(&s->sh_uri, v);
        else if (f->slot == S_PARENT) set(&s->j_parent, v);
        else if (f->slot == S_CHILD) set(&s->j_child, v);
        else set(&s->j_upmf, v);
        break;
    }
    case R_META:
        set(&s->meta, PyUnicode_DecodeUTF8(s->text, s->len, "strict"));
        ok = s->meta != NULL;
        break;
    case R_SHAPE: {
        PyObject *g = shape_tuple(s);
        if (!g) { ok = 0; break; }
        set(&s->vc_geom, g);
        break;
    }
    case R_GEOMETRY:
        if (!(f->seen & 1u)) ok = 0;  /* no shape: the element reader says so */
        break;
    case R_VISUAL:
    case R_COLLISION: {
        if (!s->vc_geom) { ok = 0; break; }
        PyObject *material;
        if (s->has_material)
            material = Py_BuildValue("(NN)", none_if_null(s->vc_diffuse), none_if_null(s->vc_ambient));
        else if (f->role == R_COLLISION)
            material = number_or_none(s->has_mu ? s->mu : s->has_bullet ? s->bullet : NAN);
        else {
            Py_INCREF(Py_None);
            material = Py_None;
        }
        PyObject *t = material ? Py_BuildValue("(NNON)", none_if_null(s->vc_name), pose_or_identity(s->vc_pose),
                                               s->vc_geom, material) : NULL;
        ok = t && PyList_Append(f->role == R_VISUAL ? s->l_visuals : s->l_collisions, t) == 0;
        Py_XDECREF(t);
        reset_vc(s);
        break;
    }
    case R_INERTIAL:
        set(&s->l_inertial, Py_BuildValue("(NN(dddddd))", pose_or_identity(s->i_pose), number_or_none(s->i_mass),
                                          s->i_inertia[0], s->i_inertia[1], s->i_inertia[2], s->i_inertia[3],
                                          s->i_inertia[4], s->i_inertia[5]));
        ok = s->l_inertial != NULL;
        break;
    case R_LINK: {
        PyObject *t = Py_BuildValue("(ONNNOO)", s->l_name, pose_or_identity(s->l_pose), empty_if_null(s->l_rel),
                                    none_if_null(s->l_inertial), s->l_visuals, s->l_collisions);
        ok = t && PyList_Append(s->links, t) == 0;
        Py_XDECREF(t);
        reset_link(s);
        break;
    }
    case R_JOINT: {
        PyObject *axis;
        if (s->has_axis)
            axis = Py_BuildValue("(NNNNN)", none_if_null(s->j_xyz), empty_if_null(s->j_expressed),
                                 empty_if_null(s->j_upmf), numbers(s->j_limit, 4), numbers(s->j_dyn, 4));
        else {
            Py_INCREF(Py_None);
            axis = Py_None;
        }
        PyObject *t = axis ? Py_BuildValue("(ONNNNNN)", s->j_name, empty_if_null(s->j_type), empty_if_null(s->j_parent),
                                           empty_if_null(s->j_child), pose_or_identity(s->j_pose), empty_if_null(s->j_rel),
                                           axis) : NULL;
        ok = t && PyList_Append(s->joints, t) == 0;
        Py_XDECREF(t);
        reset_joint(s);
        break;
    }
    default:
        break;
    }
    s->capturing = 0;
    s->depth--;
    if (!ok) decline(s);
}

static void characters(void *ctx, const xmlChar *ch, int len) {
    state *s = STATE(ctx);
    if (s->declined || !s->capturing) return;
    if (s->len + (size_t)len + 1 > s->cap) {
        size_t cap = (s->len + (size_t)len + 1) * 2;
        char *t = realloc(s->text, cap);
        if (!t) { decline(s); return; }
        s->text = t;
        s->cap = cap;
    }
    memcpy(s->text + s->len, ch, (size_t)len);
    s->len += (size_t)len;
}

/* A comment or processing instruction inside a value splits its text, which the
 * element reader joins its own way: leave it to that reader. */
static void comment(void *ctx, const xmlChar *value) {
    (void)value;
    state *s = STATE(ctx);
    if (s->capturing) decline(s);
}

static void instruction(void *ctx, const xmlChar *target, const xmlChar *data) {
    (void)target; (void)data;
    state *s = STATE(ctx);
    if (s->capturing) decline(s);
}

static void doctype(void *ctx, const xmlChar *name, const xmlChar *ext, const xmlChar *sys) {
    (void)name; (void)ext; (void)sys;
    decline(STATE(ctx));
}

static void reference(void *ctx, const xmlChar *name) {
    (void)name;
    decline(STATE(ctx));
}

static void message(void *ctx, xmlErrorPtr error) {
    (void)error;
    decline(STATE(ctx));
}

static void release(state *s) {
    reset_link(s); reset_vc(s); reset_joint(s);
    clear(&s->sh_uri); clear(&s->sh_vec);
    clear(&s->model_name); clear(&s->meta); clear(&s->links); clear(&s->joints);
    free(s->text);
}

static PyObject *scan(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer buf;
    if (!PyArg_ParseTuple(args, "y*OOs", &buf, &POSE, &IDENTITY, &META_NAMESPACE)) return NULL;
    if (!PyType_Check(POSE) || !(IDENTITY_QUAT = PyObject_GetAttr(IDENTITY, NAME_QUAT))) {
        PyBuffer_Release(&buf);
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_TypeError, "scan(data, Pose, IDENTITY, namespace)");
        return NULL;
    }
    if (buf.len > INT_MAX) {
        PyBuffer_Release(&buf);
        Py_CLEAR(IDENTITY_QUAT);
        Py_RETURN_NONE;
    }
    state *s = calloc(1, sizeof(state));
    if (!s) { PyBuffer_Release(&buf); return PyErr_NoMemory(); }
    s->depth = -1;
    s->links = PyList_New(0);
    s->joints = PyList_New(0);
    reset_joint(s);
    xmlSAXHandler sax;
    memset(&sax, 0, sizeof sax);
    sax.initialized = XML_SAX2_MAGIC;
    sax.startElementNs = start;
    sax.endElementNs = end;
    sax.characters = characters;
    sax.cdataBlock = characters;
    sax.comment = comment;
    sax.processingInstruction = instruction;
    sax.internalSubset = doctype;
    sax.externalSubset = doctype;
    sax.reference = reference;
    sax.serror = message;
    PyObject *result = NULL;
    /* The memory parser, as lxml's fromstring uses (the push parser caps a chunk's
     * look-ahead); its callbacks get the parser context, which leads to the state. */
    xmlParserCtxtPtr ctxt = xmlCreateMemoryParserCtxt(buf.buf, (int)buf.len);
    if (ctxt) {
        s->ctxt = ctxt;
        xmlSAXHandlerPtr own = ctxt->sax;
        ctxt->sax = &sax;
        ctxt->_private = s;
        /* NOENT: predefined entities in attribute values come decoded, as lxml gives
         * them (no other entity can exist: a DOCTYPE declines). */
        xmlCtxtUseOptions(ctxt, XML_PARSE_NONET | XML_PARSE_NOENT);
        xmlParseDocument(ctxt);
        if (!ctxt->wellFormed || !ctxt->nsWellFormed) s->declined = 1;
        ctxt->sax = own;
        xmlFreeParserCtxt(ctxt);
    } else {
        s->declined = 1;
    }
    PyBuffer_Release(&buf);
    if (s->declined) PyErr_Clear();  /* a text Python could not take: declined like any other */
    if (PyErr_Occurred()) {
        release(s);
        free(s);
        Py_CLEAR(IDENTITY_QUAT);
        return NULL;
    }
    if (!s->declined && s->models == 1 && s->depth == -1)
        result = Py_BuildValue("(NNOO)", none_if_null(s->model_name), none_if_null(s->meta), s->links, s->joints);
    release(s);
    free(s);
    Py_CLEAR(IDENTITY_QUAT);
    if (!result && !PyErr_Occurred()) Py_RETURN_NONE;
    return result;
}

static PyMethodDef methods[] = {
    {"scan", scan, METH_VARARGS, "scan(data, Pose, IDENTITY, namespace): the SDF reader's values in one pass, or None."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_sdf_scan", NULL, -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__sdf_scan(void) {
    int count[LONGEST + 1] = {0};
    for (int t = T_OTHER + 1; t < N_TAGS; t++) {
        size_t n = strlen(TAGS[t]);
        BY_LENGTH[n][count[n]++] = (unsigned char)t;
    }
    NAME_XYZ = PyUnicode_InternFromString("xyz");
    NAME_QUAT = PyUnicode_InternFromString("quat");
    if (!NAME_XYZ || !NAME_QUAT) return NULL;
    xmlInitParser();
    return PyModule_Create(&module);
}
