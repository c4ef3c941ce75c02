/**
 * @file test_vectors.c
 *
 * Test harness: checks the generated codec (afsmc_drive.c) and afsmc_link.c against the
 * protocol's golden vectors, then runs a few self-checks of E2E and serial framing.
 *
 * Reads one vector per line on stdin:
 *     MESSAGE ID DATA_HEX SERIAL_HEX NAME=RAW:PHYSICAL ...
 * where MESSAGE is the generated name (node 1 layout for per-driver messages, e.g. encoder_1)
 * and ID the real arbitration id. For each vector it unpacks DATA and compares every raw and
 * physical value, packs the raw values and compares the bytes, checks the E2E CRC of TORQUE and
 * ENCODER, and encodes and decodes the serial bytes. Prints "ok N" and exits 0 when all agree.
 */

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "afsmc_drive.h"
#include "afsmc_link.h"

typedef double (*get_fn)(const void *message);
typedef void (*set_fn)(void *message, double raw);
typedef double (*convert_fn)(double value);

struct signal {
    const char *name;
    get_fn get;
    set_fn set;
    convert_fn decode; /* raw -> physical */
    convert_fn encode; /* physical -> raw */
};

/* Accessors of one signal of one generated message struct. */
#define SIGNAL(MSG, SIG)                                                                       \
    static double get_##MSG##_##SIG(const void *message)                                       \
    {                                                                                          \
        return (double)((const struct afsmc_drive_##MSG##_t *)message)->SIG;                   \
    }                                                                                          \
    static void set_##MSG##_##SIG(void *message, double raw)                                   \
    {                                                                                          \
        ((struct afsmc_drive_##MSG##_t *)message)->SIG = raw;                                  \
    }                                                                                          \
    static double decode_##MSG##_##SIG(double raw)                                             \
    {                                                                                          \
        return afsmc_drive_##MSG##_##SIG##_decode(raw);                                        \
    }                                                                                          \
    static double encode_##MSG##_##SIG(double value)                                           \
    {                                                                                          \
        return (double)afsmc_drive_##MSG##_##SIG##_encode(value);                              \
    }

#define ENTRY(MSG, SIG)                                                                        \
    {                                                                                          \
        #SIG, get_##MSG##_##SIG, set_##MSG##_##SIG, decode_##MSG##_##SIG, encode_##MSG##_##SIG \
    }

/* Type-correct wrappers of the generated pack and unpack functions. */
#define CODEC(MSG)                                                                             \
    static int pack_##MSG(uint8_t *dst, const void *src, size_t size)                          \
    {                                                                                          \
        return afsmc_drive_##MSG##_pack(dst, (const struct afsmc_drive_##MSG##_t *)src, size); \
    }                                                                                          \
    static int unpack_##MSG(void *dst, const uint8_t *src, size_t size)                        \
    {                                                                                          \
        return afsmc_drive_##MSG##_unpack((struct afsmc_drive_##MSG##_t *)dst, src, size);     \
    }

SIGNAL(sync, counter)
SIGNAL(command, node_id)
SIGNAL(command, command)
SIGNAL(torque, crc)
SIGNAL(torque, counter)
SIGNAL(torque, left_nm)
SIGNAL(torque, right_nm)
SIGNAL(encoder_1, crc)
SIGNAL(encoder_1, counter)
SIGNAL(encoder_1, enabled)
SIGNAL(encoder_1, fault)
SIGNAL(encoder_1, torque_limited)
SIGNAL(encoder_1, torque_stale)
SIGNAL(encoder_1, position_counts)
SIGNAL(encoder_1, speed_rad_s)
SIGNAL(heartbeat_1, state)
SIGNAL(heartbeat_1, fault_code)
SIGNAL(heartbeat_1, protocol_major)
SIGNAL(heartbeat_1, protocol_minor)
SIGNAL(heartbeat_1, params_unsaved)
SIGNAL(heartbeat_1, wheel_side)
SIGNAL(heartbeat_1, torque_rejects)
SIGNAL(heartbeat_1, temperature_c)
SIGNAL(heartbeat_1, supply_voltage_v)
SIGNAL(fault_1, fault_code)
SIGNAL(fault_1, previous_state)
SIGNAL(fault_1, detail)
SIGNAL(fault_1, uptime_ms)
SIGNAL(param_request_1, operation)
SIGNAL(param_request_1, param_id)
SIGNAL(param_request_1, value_type)
SIGNAL(param_request_1, tag)
SIGNAL(param_request_1, value_uint32)
SIGNAL(param_request_1, value_int32)
SIGNAL(param_request_1, value_float32)
SIGNAL(param_response_1, status)
SIGNAL(param_response_1, param_id)
SIGNAL(param_response_1, value_type)
SIGNAL(param_response_1, tag)
SIGNAL(param_response_1, value_uint32)
SIGNAL(param_response_1, value_int32)
SIGNAL(param_response_1, value_float32)
SIGNAL(true_pose, sync_counter)
SIGNAL(true_pose, x_m)
SIGNAL(true_pose, y_m)
SIGNAL(true_pose, theta_rad)

CODEC(sync)
CODEC(command)
CODEC(torque)
CODEC(encoder_1)
CODEC(heartbeat_1)
CODEC(fault_1)
CODEC(param_request_1)
CODEC(param_response_1)
CODEC(true_pose)

static const struct signal sync_signals[] = {ENTRY(sync, counter)};
static const struct signal command_signals[] = {ENTRY(command, node_id), ENTRY(command, command)};
static const struct signal torque_signals[] = {
    ENTRY(torque, crc), ENTRY(torque, counter), ENTRY(torque, left_nm), ENTRY(torque, right_nm)};
static const struct signal encoder_signals[] = {
    ENTRY(encoder_1, crc),
    ENTRY(encoder_1, counter),
    ENTRY(encoder_1, enabled),
    ENTRY(encoder_1, fault),
    ENTRY(encoder_1, torque_limited),
    ENTRY(encoder_1, torque_stale),
    ENTRY(encoder_1, position_counts),
    ENTRY(encoder_1, speed_rad_s),
};
static const struct signal heartbeat_signals[] = {
    ENTRY(heartbeat_1, state),
    ENTRY(heartbeat_1, fault_code),
    ENTRY(heartbeat_1, protocol_major),
    ENTRY(heartbeat_1, protocol_minor),
    ENTRY(heartbeat_1, params_unsaved),
    ENTRY(heartbeat_1, wheel_side),
    ENTRY(heartbeat_1, torque_rejects),
    ENTRY(heartbeat_1, temperature_c),
    ENTRY(heartbeat_1, supply_voltage_v),
};
static const struct signal fault_signals[] = {
    ENTRY(fault_1, fault_code),
    ENTRY(fault_1, previous_state),
    ENTRY(fault_1, detail),
    ENTRY(fault_1, uptime_ms),
};
static const struct signal param_request_signals[] = {
    ENTRY(param_request_1, operation),
    ENTRY(param_request_1, param_id),
    ENTRY(param_request_1, value_type),
    ENTRY(param_request_1, tag),
    ENTRY(param_request_1, value_uint32),
    ENTRY(param_request_1, value_int32),
    ENTRY(param_request_1, value_float32),
};
static const struct signal param_response_signals[] = {
    ENTRY(param_response_1, status),
    ENTRY(param_response_1, param_id),
    ENTRY(param_response_1, value_type),
    ENTRY(param_response_1, tag),
    ENTRY(param_response_1, value_uint32),
    ENTRY(param_response_1, value_int32),
    ENTRY(param_response_1, value_float32),
};
static const struct signal true_pose_signals[] = {
    ENTRY(true_pose, sync_counter),
    ENTRY(true_pose, x_m),
    ENTRY(true_pose, y_m),
    ENTRY(true_pose, theta_rad),
};

struct message {
    const char *name;
    size_t length;
    int (*pack)(uint8_t *dst, const void *src, size_t size);
    int (*unpack)(void *dst, const uint8_t *src, size_t size);
    const struct signal *signals;
    size_t signal_count;
    bool e2e;
};

#define MESSAGE(MSG, SIGNALS, E2E)                                                             \
    {                                                                                          \
        #MSG, AFSMC_DRIVE_##MSG##_LENGTH, pack_##MSG, unpack_##MSG, SIGNALS,                   \
            sizeof(SIGNALS) / sizeof(SIGNALS[0]), E2E                                          \
    }

/* The generated length macros are upper case; give them the lower-case names used above. */
#define AFSMC_DRIVE_sync_LENGTH AFSMC_DRIVE_SYNC_LENGTH
#define AFSMC_DRIVE_command_LENGTH AFSMC_DRIVE_COMMAND_LENGTH
#define AFSMC_DRIVE_torque_LENGTH AFSMC_DRIVE_TORQUE_LENGTH
#define AFSMC_DRIVE_encoder_1_LENGTH AFSMC_DRIVE_ENCODER_1_LENGTH
#define AFSMC_DRIVE_heartbeat_1_LENGTH AFSMC_DRIVE_HEARTBEAT_1_LENGTH
#define AFSMC_DRIVE_fault_1_LENGTH AFSMC_DRIVE_FAULT_1_LENGTH
#define AFSMC_DRIVE_param_request_1_LENGTH AFSMC_DRIVE_PARAM_REQUEST_1_LENGTH
#define AFSMC_DRIVE_param_response_1_LENGTH AFSMC_DRIVE_PARAM_RESPONSE_1_LENGTH
#define AFSMC_DRIVE_true_pose_LENGTH AFSMC_DRIVE_TRUE_POSE_LENGTH

static const struct message messages[] = {
    MESSAGE(sync, sync_signals, false),
    MESSAGE(command, command_signals, false),
    MESSAGE(torque, torque_signals, true),
    MESSAGE(encoder_1, encoder_signals, true),
    MESSAGE(heartbeat_1, heartbeat_signals, false),
    MESSAGE(fault_1, fault_signals, false),
    MESSAGE(param_request_1, param_request_signals, false),
    MESSAGE(param_response_1, param_response_signals, false),
    MESSAGE(true_pose, true_pose_signals, false),
};

union any_message {
    struct afsmc_drive_sync_t sync;
    struct afsmc_drive_command_t command;
    struct afsmc_drive_torque_t torque;
    struct afsmc_drive_encoder_1_t encoder;
    struct afsmc_drive_heartbeat_1_t heartbeat;
    struct afsmc_drive_fault_1_t fault;
    struct afsmc_drive_param_request_1_t param_request;
    struct afsmc_drive_param_response_1_t param_response;
    struct afsmc_drive_true_pose_t true_pose;
};

static int failures = 0;

static void fail(unsigned line, const char *what)
{
    fprintf(stderr, "vector %u: %s\n", line, what);
    failures++;
}

static size_t parse_hex(const char *text, uint8_t *out, size_t capacity)
{
    size_t length = strlen(text) / 2u;
    size_t i;

    if (length > capacity) {
        return capacity + 1u;
    }
    for (i = 0u; i < length; i++) {
        unsigned value;
        if (sscanf(&text[2u * i], "%2x", &value) != 1) {
            return capacity + 1u;
        }
        out[i] = (uint8_t)value;
    }
    return length;
}

static const struct message *find_message(const char *name)
{
    size_t i;

    for (i = 0u; i < sizeof(messages) / sizeof(messages[0]); i++) {
        if (strcmp(messages[i].name, name) == 0) {
            return &messages[i];
        }
    }
    return NULL;
}

static const struct signal *find_signal(const struct message *message, const char *name)
{
    size_t i;

    for (i = 0u; i < message->signal_count; i++) {
        if (strcmp(message->signals[i].name, name) == 0) {
            return &message->signals[i];
        }
    }
    return NULL;
}

static void check_serial(unsigned line, unsigned id, const uint8_t *data, size_t length,
                         const uint8_t *serial, size_t serial_length)
{
    uint8_t out[AFSMC_SERIAL_MAX_WIRE];
    struct afsmc_serial_decoder decoder;
    struct afsmc_serial_frame frame;
    size_t written = afsmc_serial_encode((uint16_t)id, data, (uint8_t)length, out, sizeof(out));
    size_t i;
    bool got = false;

    if (written != serial_length || memcmp(out, serial, serial_length) != 0) {
        fail(line, "serial encoding differs");
    }
    afsmc_serial_decoder_init(&decoder);
    for (i = 0u; i < serial_length; i++) {
        got = afsmc_serial_decoder_feed(&decoder, serial[i], &frame);
    }
    if (!got || frame.arbitration_id != id || frame.length != length
        || memcmp(frame.data, data, length) != 0) {
        fail(line, "serial decoding differs");
    }
}

static void check_vector(unsigned line, char *text)
{
    char *name = strtok(text, " \n");
    char *id_text = strtok(NULL, " \n");
    char *data_text = strtok(NULL, " \n");
    char *serial_text = strtok(NULL, " \n");
    char *token;
    const struct message *message;
    union any_message decoded;
    union any_message built;
    uint8_t data[8];
    uint8_t packed[8];
    uint8_t serial[2u * AFSMC_SERIAL_MAX_WIRE];
    size_t length;
    size_t serial_length;
    unsigned id;

    if (name == NULL || id_text == NULL || data_text == NULL || serial_text == NULL) {
        fail(line, "malformed line");
        return;
    }
    message = find_message(name);
    if (message == NULL) {
        fail(line, "unknown message");
        return;
    }
    id = (unsigned)strtoul(id_text, NULL, 10);
    length = parse_hex(data_text, data, sizeof(data));
    serial_length = parse_hex(serial_text, serial, sizeof(serial));
    if (length != message->length || serial_length > sizeof(serial)) {
        fail(line, "bad data length");
        return;
    }
    memset(&decoded, 0, sizeof(decoded));
    memset(&built, 0, sizeof(built));
    if (message->unpack(&decoded, data, length) != 0) {
        fail(line, "unpack failed");
        return;
    }
    while ((token = strtok(NULL, " \n")) != NULL) {
        char *equals = strchr(token, '=');
        char *colon = strchr(token, ':');
        const struct signal *signal;
        double raw;
        double physical;

        if (equals == NULL || colon == NULL) {
            fail(line, "malformed signal");
            return;
        }
        *equals = '\0';
        *colon = '\0';
        signal = find_signal(message, token);
        if (signal == NULL) {
            fail(line, "unknown signal");
            return;
        }
        raw = strtod(equals + 1, NULL);
        physical = strtod(colon + 1, NULL);
        if (signal->get(&decoded) != raw) {
            fprintf(stderr, "vector %u: %s raw %.17g, expected %.17g\n", line, token,
                    signal->get(&decoded), raw);
            failures++;
        }
        if (signal->decode(raw) != physical) {
            fprintf(stderr, "vector %u: %s physical %.17g, expected %.17g\n", line, token,
                    signal->decode(raw), physical);
            failures++;
        }
        if (signal->encode(physical) != raw) {
            fprintf(stderr, "vector %u: %s encodes to %.17g, expected %.17g\n", line, token,
                    signal->encode(physical), raw);
            failures++;
        }
        signal->set(&built, raw);
    }
    memset(packed, 0xA5, sizeof(packed));
    if (message->pack(packed, &built, sizeof(packed)) != (int)length
        || memcmp(packed, data, length) != 0) {
        fail(line, "packed bytes differ");
    }
    if (message->e2e) {
        uint8_t protected_data[8];

        if (afsmc_e2e_crc((uint16_t)id, data, length) != data[0]) {
            fail(line, "E2E CRC differs");
        }
        memcpy(protected_data, data, length);
        protected_data[0] = 0u;
        protected_data[1] &= 0xF0u;
        afsmc_e2e_protect((uint16_t)id, protected_data, length, (uint8_t)(data[1] & 0x0Fu));
        if (memcmp(protected_data, data, length) != 0) {
            fail(line, "E2E protect differs");
        }
    }
    check_serial(line, id, data, length, serial, serial_length);
}

/* ------------------------------------------------------------------ self-checks */

static void expect(bool condition, const char *what)
{
    if (!condition) {
        fprintf(stderr, "self-check: %s\n", what);
        failures++;
    }
}

static void torque_frame(uint8_t *data, uint8_t counter)
{
    struct afsmc_drive_torque_t torque;

    memset(&torque, 0, sizeof(torque));
    torque.left_nm = 1000;
    torque.right_nm = -1000;
    afsmc_drive_torque_pack(data, &torque, AFSMC_TORQUE_LENGTH);
    afsmc_e2e_protect(AFSMC_TORQUE_ID, data, AFSMC_TORQUE_LENGTH, counter);
}

#define ANY AFSMC_E2E_ANY_COUNTER

static void self_checks(void)
{
    static const uint8_t check[] = "123456789";
    struct afsmc_e2e_receiver receiver;
    struct afsmc_serial_decoder decoder;
    struct afsmc_serial_frame frame;
    uint8_t data[8];
    uint8_t wire[AFSMC_SERIAL_MAX_WIRE];
    uint8_t zeros[8] = {0};
    /* Identifier 0x800 and a length byte of 3 for 1 data byte, with a good CRC-16. */
    static const uint8_t bad_id_and_length[] = {
        0x01u, 0x06u, 0x08u, 0x03u, 0x01u, 0x13u, 0x68u, 0x00u};
    size_t written;
    size_t i;
    unsigned frames = 0u;

    expect(afsmc_crc8(check, 9u) == 0xDFu, "CRC-8/AUTOSAR check value");
    expect(afsmc_crc16_ccitt_false(check, 9u) == 0x29B1u, "CRC-16/CCITT-FALSE check value");

    afsmc_e2e_receiver_init(&receiver, 3u);
    torque_frame(data, 0u);
    expect(afsmc_e2e_receive(&receiver, AFSMC_TORQUE_ID, data, 6u, 6u, ANY) == AFSMC_E2E_OK, "first");
    expect(afsmc_e2e_receive(&receiver, AFSMC_TORQUE_ID, data, 6u, 6u, ANY) == AFSMC_E2E_REPEATED,
           "repeated counter rejected");
    torque_frame(data, 1u);
    data[3] ^= 0x01u;
    expect(afsmc_e2e_receive(&receiver, AFSMC_TORQUE_ID, data, 6u, 6u, ANY) == AFSMC_E2E_CRC,
           "bad CRC rejected");
    expect(afsmc_e2e_receive(&receiver, AFSMC_TORQUE_ID, data, 5u, 6u, ANY) == AFSMC_E2E_LENGTH,
           "wrong length rejected");
    torque_frame(data, 3u);
    expect(afsmc_e2e_receive(&receiver, AFSMC_TORQUE_ID, data, 6u, 6u, ANY) == AFSMC_E2E_OK,
           "advance by 3 accepted");
    torque_frame(data, 8u);
    expect(afsmc_e2e_receive(&receiver, AFSMC_TORQUE_ID, data, 6u, 6u, ANY)
               == AFSMC_E2E_OUT_OF_SEQUENCE,
           "jump by 5 rejected");
    torque_frame(data, 9u);
    expect(afsmc_e2e_receive(&receiver, AFSMC_TORQUE_ID, data, 6u, 6u, ANY) == AFSMC_E2E_OK,
           "resynchronised after a jump");
    expect(receiver.accepted == 3u && receiver.repeated == 1u && receiver.crc_errors == 1u
               && receiver.length_errors == 1u && receiver.out_of_sequence == 1u
               && receiver.lost == 2u,
           "E2E counts");

    /* A driver knows the cycle: the low 4 bits of the last SYNC counter. */
    afsmc_e2e_receiver_init(&receiver, 3u);
    torque_frame(data, 4u);
    expect(afsmc_e2e_receive(&receiver, AFSMC_TORQUE_ID, data, 6u, 6u, 0x24u) == AFSMC_E2E_OK,
           "counter of this cycle accepted");
    expect(afsmc_e2e_receive(&receiver, AFSMC_TORQUE_ID, data, 6u, 6u, 0x25u)
               == AFSMC_E2E_UNEXPECTED,
           "counter of another cycle rejected");
    expect(afsmc_e2e_receive(&receiver, AFSMC_TORQUE_ID, data, 6u, 6u, 0x24u)
               == AFSMC_E2E_REPEATED,
           "second frame of a cycle rejected");
    torque_frame(data, 12u);
    expect(afsmc_e2e_receive(&receiver, AFSMC_TORQUE_ID, data, 6u, 6u, 0x2Cu) == AFSMC_E2E_OK,
           "a gap of cycles is no error when the counter matches the cycle");
    torque_frame(data, 15u);
    expect(afsmc_e2e_receive(&receiver, AFSMC_TORQUE_ID, data, 6u, 6u, 0xFF) == AFSMC_E2E_OK,
           "SYNC counter 255 is cycle 15, not an unknown cycle");
    torque_frame(data, 1u);
    expect(afsmc_e2e_receive(&receiver, AFSMC_TORQUE_ID, data, 6u, 6u, 0xFF)
               == AFSMC_E2E_UNEXPECTED,
           "with SYNC counter 255 another counter is rejected");
    expect(receiver.accepted == 3u && receiver.unexpected == 2u && receiver.repeated == 1u,
           "E2E counts with a known cycle");

    written = afsmc_serial_encode(0x7FFu, zeros, 8u, wire, sizeof(wire));
    expect(written == AFSMC_SERIAL_MAX_WIRE, "longest serial frame");
    for (i = 0u; i + 1u < written; i++) {
        expect(wire[i] != 0u, "no zero inside a COBS packet");
    }
    expect(afsmc_serial_encode(0x800u, zeros, 8u, wire, sizeof(wire)) == 0u, "29-bit id refused");
    expect(afsmc_serial_encode(0x001u, zeros, 9u, wire, sizeof(wire)) == 0u, "9 bytes refused");

    afsmc_serial_decoder_init(&decoder);
    for (i = 0u; i < 40u; i++) {
        (void)afsmc_serial_decoder_feed(&decoder, (uint8_t)(0x11u + i), &frame); /* garbage */
    }
    (void)afsmc_serial_decoder_feed(&decoder, 0x00u, &frame);
    for (i = 0u; i < 3u; i++) {
        (void)afsmc_serial_decoder_feed(&decoder, (uint8_t)(0x21u + i), &frame); /* a stub */
    }
    (void)afsmc_serial_decoder_feed(&decoder, 0x00u, &frame);
    written = afsmc_serial_encode(0x041u, zeros, 8u, wire, sizeof(wire));
    for (i = 0u; i < written; i++) {
        frames += afsmc_serial_decoder_feed(&decoder, wire[i], &frame) ? 1u : 0u;
    }
    expect(frames == 1u && frame.arbitration_id == 0x041u && frame.length == 8u,
           "decoder resynchronises after garbage");
    expect(decoder.overlong == 1u && decoder.dropped_bytes == 43u && decoder.frames == 1u,
           "decoder counts what it dropped");

    /* A packet is counted by the first check it fails (PROTOCOL.md section 9). */
    afsmc_serial_decoder_init(&decoder);
    written = afsmc_serial_encode(0x041u, zeros, 2u, wire, sizeof(wire));
    wire[3] = 3u; /* the length byte, 2 before: its CRC no longer matches */
    for (i = 0u; i < written; i++) {
        (void)afsmc_serial_decoder_feed(&decoder, wire[i], &frame);
    }
    for (i = 0u; i < sizeof(bad_id_and_length); i++) {
        (void)afsmc_serial_decoder_feed(&decoder, bad_id_and_length[i], &frame);
    }
    expect(decoder.crc_errors == 1u && decoder.length_errors == 1u && decoder.id_errors == 0u
               && decoder.dropped_bytes == (uint32_t)(written - 1u) + 7u && decoder.frames == 0u,
           "decoder counts a packet by the first check it fails");
}

int main(void)
{
    char line[4096];
    unsigned count = 0u;

    self_checks();
    while (fgets(line, sizeof(line), stdin) != NULL) {
        if (strspn(line, " \t\r\n") == strlen(line)) {
            continue;
        }
        count++;
        check_vector(count, line);
    }
    if (failures != 0) {
        fprintf(stderr, "%d failures\n", failures);
        return 1;
    }
    printf("ok %u\n", count);
    return 0;
}
