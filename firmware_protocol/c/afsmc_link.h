/**
 * @file afsmc_link.h
 *
 * AFSMC motor-driver protocol: the parts a DBC cannot describe. AUTOSAR E2E Profile 2 on
 * ENCODER and TORQUE (CRC-8 0x2F, data ids, the receiver's counter check) and the serial-link
 * framing (COBS packets carrying identifier, length, data and CRC-16/CCITT-FALSE, each ended by
 * a 0x00 byte). Frame layouts are in afsmc_drive.h, generated from afsmc_drive.dbc.
 * See PROTOCOL.md. C99, no allocation, no global state.
 */

#ifndef AFSMC_LINK_H
#define AFSMC_LINK_H

#ifdef __cplusplus
extern "C" {
#endif

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define AFSMC_PROTOCOL_VERSION_MAJOR (1u)
#define AFSMC_PROTOCOL_VERSION_MINOR (0u)

/* Identifiers: fixed for host messages, base + node id (1..31) for per-driver messages. */
#define AFSMC_COMMAND_ID (0x000u)
#define AFSMC_SYNC_ID (0x001u)
#define AFSMC_TORQUE_ID (0x002u)
#define AFSMC_FAULT_BASE (0x020u)
#define AFSMC_ENCODER_BASE (0x040u)
#define AFSMC_PARAM_REQUEST_BASE (0x060u)
#define AFSMC_PARAM_RESPONSE_BASE (0x080u)
#define AFSMC_HEARTBEAT_BASE (0x0A0u)
#define AFSMC_TRUE_POSE_ID (0x7F0u)
#define AFSMC_NODE_ID_MIN (1u)
#define AFSMC_NODE_ID_MAX (31u)
#define AFSMC_BROADCAST_NODE_ID (0u)

#define AFSMC_TORQUE_LENGTH (6u)
#define AFSMC_ENCODER_LENGTH (8u)

/* ------------------------------------------------------------------ E2E Profile 2 */

/** CRC-8/AUTOSAR (poly 0x2F, init 0xFF, final XOR 0xFF) of data; "123456789" gives 0xDF. */
uint8_t afsmc_crc8(const uint8_t *data, size_t length);

/** Profile 2 data id of a message at a counter: (arbitration_id + 16 * counter) mod 256. */
uint8_t afsmc_e2e_data_id(uint16_t arbitration_id, uint8_t counter);

/** The CRC byte 0 of a protected frame must hold: CRC-8 over data[1..length-1], then the
 *  data id of the counter in the low nibble of data[1]. length must be at least 2. */
uint8_t afsmc_e2e_crc(uint16_t arbitration_id, const uint8_t *data, size_t length);

/** Put counter (0..15) in the low nibble of data[1] and the CRC in data[0]; call after packing.
 *  A length below 2 leaves the data as it is. */
void afsmc_e2e_protect(uint16_t arbitration_id, uint8_t *data, size_t length, uint8_t counter);

/** Pass as expected_counter when the receiver does not know the cycle's counter (outside
 *  0..255, so that no SYNC counter is taken for it). */
#define AFSMC_E2E_ANY_COUNTER (-1)

enum afsmc_e2e_result {
    AFSMC_E2E_OK = 0,
    AFSMC_E2E_LENGTH,          /* wrong data length */
    AFSMC_E2E_CRC,             /* CRC mismatch */
    AFSMC_E2E_UNEXPECTED,      /* not the counter of this cycle */
    AFSMC_E2E_REPEATED,        /* counter equals the last accepted one */
    AFSMC_E2E_OUT_OF_SEQUENCE, /* counter went back or jumped by more than max_delta */
};

/** Receiver-side state of one protected stream (one sender, one message). */
struct afsmc_e2e_receiver {
    uint8_t max_delta;    /* accepted counter advance, 1..7; 3 by default */
    bool has_last;        /* false until the first accepted frame */
    uint8_t last_counter; /* counter of the last accepted frame */
    uint32_t accepted;
    uint32_t lost;        /* frames missing between accepted ones */
    uint32_t length_errors;
    uint32_t crc_errors;
    uint32_t unexpected;
    uint32_t repeated;
    uint32_t out_of_sequence;
};

void afsmc_e2e_receiver_init(struct afsmc_e2e_receiver *receiver, uint8_t max_delta);

/** Check one frame of the stream and count the outcome (PROTOCOL.md section 7.2). A frame is
 *  accepted (AFSMC_E2E_OK) when length == expected_length, the CRC matches, and its counter
 *  differs from the last accepted one and either equals the low 4 bits of expected_counter
 *  (the last SYNC counter, 0..255, as received) or, with AFSMC_E2E_ANY_COUNTER, advanced by
 *  1..max_delta since the
 *  last accepted frame. After AFSMC_E2E_OUT_OF_SEQUENCE the received counter becomes the
 *  reference, so that the stream resynchronises. A driver applies a TORQUE frame and feeds its
 *  watchdog only on AFSMC_E2E_OK. */
enum afsmc_e2e_result afsmc_e2e_receive(struct afsmc_e2e_receiver *receiver,
                                        uint16_t arbitration_id,
                                        const uint8_t *data,
                                        size_t length,
                                        size_t expected_length,
                                        int expected_counter);

/* ------------------------------------------------------------------ serial framing */

#define AFSMC_SERIAL_MAX_DATA (8u)
#define AFSMC_SERIAL_MAX_PACKET (13u)  /* id (2) + length (1) + data (8) + CRC-16 (2) */
#define AFSMC_SERIAL_MAX_ENCODED (14u) /* COBS of the longest packet, delimiter excluded */
#define AFSMC_SERIAL_MAX_WIRE (15u)    /* bytes on the wire for one frame, delimiter included */

/** CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final XOR); "123456789"
 *  gives 0x29B1. */
uint16_t afsmc_crc16_ccitt_false(const uint8_t *data, size_t length);

/** Write the serial bytes of one frame (COBS packet and 0x00 delimiter) to out, which must
 *  hold AFSMC_SERIAL_MAX_WIRE bytes. Returns the number of bytes written, or 0 if
 *  arbitration_id > 0x7FF, length > 8 or out_size < AFSMC_SERIAL_MAX_WIRE. */
size_t afsmc_serial_encode(uint16_t arbitration_id,
                           const uint8_t *data,
                           uint8_t length,
                           uint8_t *out,
                           size_t out_size);

struct afsmc_serial_frame {
    uint16_t arbitration_id;
    uint8_t length;
    uint8_t data[AFSMC_SERIAL_MAX_DATA];
};

/** Streaming decoder: feed bytes one at a time; it resynchronises on each 0x00. */
struct afsmc_serial_decoder {
    uint8_t buffer[AFSMC_SERIAL_MAX_ENCODED];
    size_t fill;
    bool skipping; /* an overlong run is being dropped up to the next delimiter */
    uint32_t frames;
    uint32_t dropped_bytes;
    uint32_t cobs_errors;
    uint32_t length_errors;
    uint32_t crc_errors;
    uint32_t id_errors;
    uint32_t overlong;
};

void afsmc_serial_decoder_init(struct afsmc_serial_decoder *decoder);

/** Feed one byte. Returns true when it completed a good frame, then stored in *frame. */
bool afsmc_serial_decoder_feed(struct afsmc_serial_decoder *decoder,
                               uint8_t byte,
                               struct afsmc_serial_frame *frame);

#ifdef __cplusplus
}
#endif

#endif
