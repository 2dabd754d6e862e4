/*
 * A stand-in for libphidget22: the same C ABI as the subset of phidget22 that magtrack-phidget
 * calls (prototypes as in libphidget22's phidget.gen.h and class/magnetometer.gen.h; return and
 * error-event codes as in its types.gen.h), simulating one PhidgetSpatial magnetometer.
 *
 * After Phidget_openWaitForAttachment finds the scripted device, a device thread (pthread, so the
 * callbacks come from a foreign thread as they do from the library's dispatch thread) fires:
 *   attach, n1 readings, [a burst of readings, StandIn_burst], error event EEPHIDGET_SATURATION,
 *   [one reading of PUNK_DBL], error event EEPHIDGET_OK ("cleared"), n2 readings, detach, a pause,
 *   attach again (with the default data interval, 1000 ms, as a re-plugged device),
 *   n3 readings, then nothing until Phidget_close.
 * Reading k (counted from 0 over the whole run) has the field, in gauss,
 *   (0.125 + 0.001 k, -0.25 + 0.002 k, 0.5 - 0.0005 k)
 * and the timestamp, in ms, 0.25 + (sum of the data intervals in force at each reading since the
 * last attach, this one included). Readings come one data interval apart, the interval in force when each is
 * waited for (PhidgetMagnetometer_setDataInterval wakes the wait and restarts it).
 *
 * Phidget_close is well behaved: once it returns no callback runs (callbacks fire under a lock
 * that close takes, and close joins the device thread). With fire_after_close set, it then
 * misbehaves on purpose, as libphidget22 can when an event is in flight during close: a detached
 * thread calls the field handler once more, 50 ms later, with the context it was given.
 *
 * Test-only exports: StandIn_script(...) sets up the device before a channel is opened;
 * StandIn_get(name) reads what the driver did (see the names at the end).
 * One instance of this library serves one channel at a time: load a separate copy per test.
 */

#include <errno.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

typedef void *PhidgetHandle;
typedef void *PhidgetMagnetometerHandle;
typedef unsigned int PhidgetReturnCode;

typedef void (*AttachCb)(PhidgetHandle ch, void *ctx);
typedef void (*ErrorCb)(PhidgetHandle ch, void *ctx, unsigned int code, const char *description);
typedef void (*FieldCb)(PhidgetMagnetometerHandle ch, void *ctx, const double field[3],
                        double timestamp);

#define EPHIDGET_OK 0x0
#define EPHIDGET_TIMEOUT 0x3
#define EPHIDGET_INVALIDARG 0x15
#define EPHIDGET_NOTATTACHED 0x34
#define EPHIDGET_UNEXPECTED 0x1c
#define EEPHIDGET_OK 0x1000
#define EEPHIDGET_SATURATION 0x1009
#define PUNK_DBL 1e300
/* The device's data interval until the driver sets one (after every attach): long, so even a
 * slow driver sets its own before the first reading. */
#define DEFAULT_INTERVAL 1000

struct channel {
	int32_t serial;
	int channel;
	int hub_port;
	AttachCb attach;
	void *attach_ctx;
	AttachCb detach;
	void *detach_ctx;
	ErrorCb error;
	void *error_ctx;
	FieldCb field;
	void *field_ctx;

	pthread_mutex_t lock; /* guards the fields below; held while a callback runs */
	pthread_cond_t cond;
	int open;
	int closed;
	int attached;
	int attach_fired;
	uint32_t interval;
	int interval_changed;
	pthread_t thread;
	int thread_started;
};

/* The script (StandIn_script). */
static int32_t script_serial = 424242;
static int script_present = 1;
static uint32_t script_min_interval = 4;
static uint32_t script_max_interval = 1000;
static int script_n1 = 3, script_n2 = 3, script_n3 = 3;
static int script_saturate = 1;
static int script_fire_after_close = 0;
static int script_burst = 0;

/* What the driver did (StandIn_get). */
static int64_t rec_creates, rec_deletes, rec_closes, rec_opens;
static int64_t rec_serial = -100, rec_channel = -100, rec_hub_port = -1;
static int64_t rec_open_timeout = -1;
static int64_t rec_interval = -1, rec_interval_calls;
static int64_t rec_reset_calls;
static int64_t rec_handlers_set;
static int64_t rec_field_callbacks;
static int64_t rec_callbacks_after_close; /* atomic */
static int64_t rec_late_fired;            /* atomic */

static struct channel *the_channel;

void StandIn_script(int32_t device_serial, int present, uint32_t min_interval,
                    uint32_t max_interval, int n1, int n2, int n3, int saturate,
                    int fire_after_close) {
	script_serial = device_serial;
	script_present = present;
	script_min_interval = min_interval;
	script_max_interval = max_interval;
	script_n1 = n1;
	script_n2 = n2;
	script_n3 = n3;
	script_saturate = saturate;
	script_fire_after_close = fire_after_close;
}

/* After the first n1 readings, `n` more back to back, without waiting: a consumer that cannot
 * keep up. */
void StandIn_burst(int n) {
	script_burst = n;
}

int64_t StandIn_get(const char *name) {
	static const struct {
		const char *name;
		int64_t *value;
	} table[] = {
	    {"creates", &rec_creates},
	    {"deletes", &rec_deletes},
	    {"closes", &rec_closes},
	    {"opens", &rec_opens},
	    {"serial_number", &rec_serial},
	    {"channel", &rec_channel},
	    {"hub_port", &rec_hub_port},
	    {"open_timeout", &rec_open_timeout},
	    {"data_interval", &rec_interval},
	    {"data_interval_calls", &rec_interval_calls},
	    {"reset_correction_calls", &rec_reset_calls},
	    {"handlers_set", &rec_handlers_set},
	    {"field_callbacks", &rec_field_callbacks},
	    {"callbacks_after_close", &rec_callbacks_after_close},
	    {"late_callbacks_fired", &rec_late_fired},
	};
	for (size_t i = 0; i < sizeof(table) / sizeof(table[0]); i++)
		if (strcmp(table[i].name, name) == 0)
			return __atomic_load_n(table[i].value, __ATOMIC_SEQ_CST);
	return -999;
}

static struct channel *cast(void *h) {
	return (h != NULL && h == (void *)the_channel) ? (struct channel *)h : NULL;
}

/* ---- the device thread ---- */

/* Waits one data interval; returns 1 when the channel is closing. Called with the lock held. */
static int wait_interval(struct channel *c, uint32_t *used) {
	for (;;) {
		uint32_t ms = c->interval;
		struct timespec deadline;
		clock_gettime(CLOCK_REALTIME, &deadline);
		deadline.tv_sec += ms / 1000;
		deadline.tv_nsec += (long)(ms % 1000) * 1000000L;
		if (deadline.tv_nsec >= 1000000000L) {
			deadline.tv_sec += 1;
			deadline.tv_nsec -= 1000000000L;
		}
		c->interval_changed = 0;
		int rc = 0;
		while (!c->closed && !c->interval_changed && rc != ETIMEDOUT)
			rc = pthread_cond_timedwait(&c->cond, &c->lock, &deadline);
		if (c->closed)
			return 1;
		if (c->interval_changed)
			continue; /* restart with the new interval */
		*used = ms;
		return 0;
	}
}

static int reading_index; /* k */
static double reading_ts = 0.25;

static void fire_reading(struct channel *c, int punk) {
	double f[3];
	int k = reading_index++;
	if (punk) {
		f[0] = f[1] = f[2] = PUNK_DBL;
	} else {
		f[0] = 0.125 + 0.001 * k;
		f[1] = -0.25 + 0.002 * k;
		f[2] = 0.5 - 0.0005 * k;
	}
	rec_field_callbacks++;
	if (c->closed) /* cannot happen: callbacks fire under the lock close takes */
		__atomic_add_fetch(&rec_callbacks_after_close, 1, __ATOMIC_SEQ_CST);
	if (c->field)
		c->field(c, c->field_ctx, f, reading_ts);
}

/* Returns 1 when closing. */
static int readings(struct channel *c, int n) {
	for (int i = 0; i < n; i++) {
		uint32_t used;
		if (wait_interval(c, &used))
			return 1;
		reading_ts += used;
		fire_reading(c, 0);
	}
	return 0;
}

static void fire_attach(struct channel *c) {
	c->attached = 1;
	if (c->attach)
		c->attach(c, c->attach_ctx);
	c->attach_fired = 1;
	pthread_cond_broadcast(&c->cond);
}

static void *device_thread(void *arg) {
	struct channel *c = arg;
	uint32_t used;
	pthread_mutex_lock(&c->lock);
	fire_attach(c);
	if (readings(c, script_n1))
		goto out;
	for (int i = 0; i < script_burst; i++) {
		reading_ts += c->interval;
		fire_reading(c, 0);
	}
	if (c->error)
		c->error(c, c->error_ctx, EEPHIDGET_SATURATION, "Magnetic field saturated");
	if (script_saturate) {
		if (wait_interval(c, &used))
			goto out;
		reading_ts += used;
		fire_reading(c, 1);
	}
	if (c->error)
		c->error(c, c->error_ctx, EEPHIDGET_OK, "Saturation cleared");
	if (readings(c, script_n2))
		goto out;
	c->attached = 0;
	if (c->detach)
		c->detach(c, c->detach_ctx);
	for (int i = 0; i < 3; i++)
		if (wait_interval(c, &used))
			goto out;
	/* A re-attached device comes back with its default data interval and correction, and its
	 * clock restarted. */
	c->interval = DEFAULT_INTERVAL;
	reading_ts = 0.25;
	fire_attach(c);
	if (readings(c, script_n3))
		goto out;
	while (!c->closed)
		pthread_cond_wait(&c->cond, &c->lock);
out:
	pthread_mutex_unlock(&c->lock);
	return NULL;
}

/* ---- the library's API ---- */

PhidgetReturnCode PhidgetMagnetometer_create(PhidgetMagnetometerHandle *ch) {
	if (ch == NULL || the_channel != NULL)
		return EPHIDGET_UNEXPECTED;
	struct channel *c = calloc(1, sizeof(*c));
	if (c == NULL)
		return EPHIDGET_UNEXPECTED;
	c->serial = -1;
	c->channel = -1;
	c->hub_port = -1;
	c->interval = DEFAULT_INTERVAL;
	pthread_mutex_init(&c->lock, NULL);
	pthread_cond_init(&c->cond, NULL);
	the_channel = c;
	reading_index = 0;
	reading_ts = 0.25;
	rec_creates++;
	*ch = c;
	return EPHIDGET_OK;
}

/* A setter of the addressing: kept in the channel and recorded for the test. */
#define ADDRESS_SETTER(name, type, field, record)                   \
	PhidgetReturnCode name(PhidgetHandle ch, type value) {      \
		struct channel *c = cast(ch);                       \
		if (!c)                                             \
			return EPHIDGET_INVALIDARG;                 \
		c->field = value;                                   \
		record = value;                                     \
		return EPHIDGET_OK;                                 \
	}

ADDRESS_SETTER(Phidget_setDeviceSerialNumber, int32_t, serial, rec_serial)
ADDRESS_SETTER(Phidget_setChannel, int, channel, rec_channel)
ADDRESS_SETTER(Phidget_setHubPort, int, hub_port, rec_hub_port)

PhidgetReturnCode Phidget_getDeviceSerialNumber(PhidgetHandle ch, int32_t *serial) {
	struct channel *c = cast(ch);
	if (!c || !serial)
		return EPHIDGET_INVALIDARG;
	*serial = c->attached ? script_serial : c->serial;
	return EPHIDGET_OK;
}

#define SET_HANDLER(fn, type, member)                                                      \
	PhidgetReturnCode fn(PhidgetHandle ch, type fptr, void *ctx) {                         \
		struct channel *c = cast(ch);                                                      \
		if (!c)                                                                            \
			return EPHIDGET_INVALIDARG;                                                    \
		pthread_mutex_lock(&c->lock);                                                      \
		c->member = fptr;                                                                  \
		c->member##_ctx = ctx;                                                             \
		pthread_mutex_unlock(&c->lock);                                                    \
		rec_handlers_set++;                                                                \
		return EPHIDGET_OK;                                                                \
	}
SET_HANDLER(Phidget_setOnAttachHandler, AttachCb, attach)
SET_HANDLER(Phidget_setOnDetachHandler, AttachCb, detach)
SET_HANDLER(Phidget_setOnErrorHandler, ErrorCb, error)
SET_HANDLER(PhidgetMagnetometer_setOnMagneticFieldChangeHandler, FieldCb, field)

PhidgetReturnCode Phidget_openWaitForAttachment(PhidgetHandle ch, uint32_t timeout) {
	struct channel *c = cast(ch);
	if (!c)
		return EPHIDGET_INVALIDARG;
	rec_opens++;
	rec_open_timeout = timeout;
	pthread_mutex_lock(&c->lock);
	c->open = 1;
	int matches = script_present && (c->serial == -1 || c->serial == script_serial) &&
	              (c->channel == -1 || c->channel == 0);
	if (!matches) {
		pthread_mutex_unlock(&c->lock);
		usleep((useconds_t)(timeout < 2000 ? timeout : 2000) * 1000);
		return EPHIDGET_TIMEOUT;
	}
	if (pthread_create(&c->thread, NULL, device_thread, c) != 0) {
		pthread_mutex_unlock(&c->lock);
		return EPHIDGET_UNEXPECTED;
	}
	c->thread_started = 1;
	while (!c->attach_fired)
		pthread_cond_wait(&c->cond, &c->lock);
	pthread_mutex_unlock(&c->lock);
	return EPHIDGET_OK;
}

struct late_call {
	FieldCb field;
	void *ctx;
	void *handle;
};

static void *late_thread(void *arg) {
	struct late_call call = *(struct late_call *)arg;
	free(arg);
	usleep(50 * 1000);
	double f[3] = {9.0, 9.0, 9.0};
	__atomic_add_fetch(&rec_late_fired, 1, __ATOMIC_SEQ_CST);
	__atomic_add_fetch(&rec_callbacks_after_close, 1, __ATOMIC_SEQ_CST);
	if (call.field)
		call.field(call.handle, call.ctx, f, 1e6);
	return NULL;
}

PhidgetReturnCode Phidget_close(PhidgetHandle ch) {
	struct channel *c = cast(ch);
	if (!c)
		return EPHIDGET_INVALIDARG;
	rec_closes++;
	pthread_mutex_lock(&c->lock);
	int was_open = c->open;
	c->open = 0;
	c->closed = 1;
	c->attached = 0;
	pthread_cond_broadcast(&c->cond);
	pthread_mutex_unlock(&c->lock);
	if (c->thread_started) {
		pthread_join(c->thread, NULL);
		c->thread_started = 0;
	}
	if (was_open && script_fire_after_close) {
		struct late_call *call = malloc(sizeof(*call));
		if (call) {
			call->field = c->field;
			call->ctx = c->field_ctx;
			call->handle = c;
			pthread_t t;
			if (pthread_create(&t, NULL, late_thread, call) == 0)
				pthread_detach(t);
			else
				free(call);
		}
	}
	return EPHIDGET_OK;
}

PhidgetReturnCode PhidgetMagnetometer_delete(PhidgetMagnetometerHandle *ch) {
	if (ch == NULL)
		return EPHIDGET_INVALIDARG;
	struct channel *c = cast(*ch);
	if (!c)
		return EPHIDGET_INVALIDARG;
	if (c->open || c->thread_started)
		Phidget_close(c);
	rec_deletes++;
	pthread_mutex_destroy(&c->lock);
	pthread_cond_destroy(&c->cond);
	the_channel = NULL;
	free(c);
	*ch = NULL;
	return EPHIDGET_OK;
}

/* A getter of a scripted device limit: known only while attached. */
#define LIMIT_GETTER(name, scripted)                                      \
	PhidgetReturnCode name(PhidgetMagnetometerHandle ch, uint32_t *v) { \
		struct channel *c = cast(ch);                               \
		if (!c || !v)                                               \
			return EPHIDGET_INVALIDARG;                         \
		if (!c->attached)                                           \
			return EPHIDGET_NOTATTACHED;                        \
		*v = scripted;                                              \
		return EPHIDGET_OK;                                         \
	}

LIMIT_GETTER(PhidgetMagnetometer_getMinDataInterval, script_min_interval)
LIMIT_GETTER(PhidgetMagnetometer_getMaxDataInterval, script_max_interval)

PhidgetReturnCode PhidgetMagnetometer_setDataInterval(PhidgetMagnetometerHandle ch, uint32_t v) {
	struct channel *c = cast(ch);
	if (!c)
		return EPHIDGET_INVALIDARG;
	rec_interval_calls++;
	pthread_mutex_lock(&c->lock);
	if (!c->attached) {
		pthread_mutex_unlock(&c->lock);
		return EPHIDGET_NOTATTACHED;
	}
	if (v < script_min_interval || v > script_max_interval) {
		pthread_mutex_unlock(&c->lock);
		return EPHIDGET_INVALIDARG;
	}
	c->interval = v;
	c->interval_changed = 1;
	rec_interval = v;
	pthread_cond_broadcast(&c->cond);
	pthread_mutex_unlock(&c->lock);
	return EPHIDGET_OK;
}

PhidgetReturnCode PhidgetMagnetometer_resetCorrectionParameters(PhidgetMagnetometerHandle ch) {
	struct channel *c = cast(ch);
	if (!c)
		return EPHIDGET_INVALIDARG;
	if (!c->attached)
		return EPHIDGET_NOTATTACHED;
	rec_reset_calls++;
	return EPHIDGET_OK;
}

PhidgetReturnCode Phidget_getErrorDescription(PhidgetReturnCode code, const char **text) {
	if (text == NULL)
		return EPHIDGET_INVALIDARG;
	switch (code) {
	case EPHIDGET_OK:
		*text = "Success";
		break;
	case EPHIDGET_TIMEOUT:
		*text = "Timed Out";
		break;
	case EPHIDGET_INVALIDARG:
		*text = "Invalid Argument";
		break;
	case EPHIDGET_NOTATTACHED:
		*text = "Device not Attached";
		break;
	default:
		*text = "Unexpected Error";
		break;
	}
	return EPHIDGET_OK;
}

PhidgetReturnCode Phidget_getLibraryVersion(const char **version) {
	if (version == NULL)
		return EPHIDGET_INVALIDARG;
	*version = "phidget22 stand-in (magtrack tests)";
	return EPHIDGET_OK;
}
