/**
 * @file afsmc_link.c
 *
 * E2E Profile 2 and serial framing of the AFSMC motor-driver protocol; see afsmc_link.h.
 */

#include "afsmc_link.h"

#include <string.h>

/* ------------------------------------------------------------------ CRCs */

static uint8_t crc8_update(uint8_t crc, uint8_t byte)
{
    unsigned bit;

    crc ^= byte;
    for (bit = 0u; bit < 8u; bit++) {
        crc = (uint8_t)((crc & 0x80u) != 0u ? ((unsigned)crc << 1) ^ 0x2Fu : (unsigned)crc << 1);
    }
    return crc;
}

uint8_t afsmc_crc8(const uint8_t *data, size_t length)
{
    uint8_t crc = 0xFFu;
    size_t i;

    for (i = 0u; i < length; i++) {
        crc = crc8_update(crc, data[i]);
    }
    return (uint8_t)(crc ^ 0xFFu);
}

uint16_t afsmc_crc16_ccitt_false(const uint8_t *data, size_t length)
{
    uint16_t crc = 0xFFFFu;
    size_t i;
    unsigned bit;

    for (i = 0u; i < length; i++) {
        crc ^= (uint16_t)((uint16_t)data[i] << 8);
        for (bit = 0u; bit < 8u; bit++) {
            crc = (uint16_t)((crc & 0x8000u) != 0u ? ((unsigned)crc << 1) ^ 0x1021u : (unsigned)crc << 1);
        }
    }
    return crc;
}

/* ------------------------------------------------------------------ E2E Profile 2 */

uint8_t afsmc_e2e_data_id(uint16_t arbitration_id, uint8_t counter)
{
    return (uint8_t)((arbitration_id + 16u * (counter & 0x0Fu)) & 0xFFu);
}

uint8_t afsmc_e2e_crc(uint16_t arbitration_id, const uint8_t *data, size_t length)
{
    uint8_t crc = 0xFFu;
    size_t i;

    for (i = 1u; i < length; i++) {
        crc = crc8_update(crc, data[i]);
    }
    crc = crc8_update(crc, afsmc_e2e_data_id(arbitration_id, (uint8_t)(data[1] & 0x0Fu)));
    return (uint8_t)(crc ^ 0xFFu);
}

void afsmc_e2e_protect(uint16_t arbitration_id, uint8_t *data, size_t length, uint8_t counter)
{
    if (length < 2u) {
        return; /* no room for the CRC and the counter: not a protected frame */
    }
    data[1] = (uint8_t)((data[1] & 0xF0u) | (counter & 0x0Fu));
    data[0] = afsmc_e2e_crc(arbitration_id, data, length);
}

void afsmc_e2e_receiver_init(struct afsmc_e2e_receiver *receiver, uint8_t max_delta)
{
    memset(receiver, 0, sizeof(*receiver));
    receiver->max_delta = (max_delta >= 1u && max_delta <= 7u) ? max_delta : 3u;
}

enum afsmc_e2e_result afsmc_e2e_receive(struct afsmc_e2e_receiver *receiver,
                                        uint16_t arbitration_id,
                                        const uint8_t *data,
                                        size_t length,
                                        size_t expected_length,
                                        int expected_counter)
{
    uint8_t counter;
    uint8_t delta;

    if (length != expected_length || length < 2u) {
        receiver->length_errors++;
        return AFSMC_E2E_LENGTH;
    }
    if (data[0] != afsmc_e2e_crc(arbitration_id, data, length)) {
        receiver->crc_errors++;
        return AFSMC_E2E_CRC;
    }
    counter = (uint8_t)(data[1] & 0x0Fu);
    if (expected_counter != AFSMC_E2E_ANY_COUNTER
        && counter != ((unsigned)expected_counter & 0x0Fu)) {
        receiver->unexpected++;
        return AFSMC_E2E_UNEXPECTED;
    }
    if (receiver->has_last) {
        delta = (uint8_t)((counter - receiver->last_counter) & 0x0Fu);
        if (delta == 0u) {
            receiver->repeated++;
            return AFSMC_E2E_REPEATED;
        }
        if (delta > receiver->max_delta && expected_counter == AFSMC_E2E_ANY_COUNTER) {
            receiver->out_of_sequence++;
            receiver->last_counter = counter;
            return AFSMC_E2E_OUT_OF_SEQUENCE;
        }
        receiver->lost += (uint32_t)(delta - 1u);
    }
    receiver->has_last = true;
    receiver->last_counter = counter;
    receiver->accepted++;
    return AFSMC_E2E_OK;
}

/* ------------------------------------------------------------------ serial framing */

size_t afsmc_serial_encode(uint16_t arbitration_id,
                           const uint8_t *data,
                           uint8_t length,
                           uint8_t *out,
                           size_t out_size)
{
    uint8_t packet[AFSMC_SERIAL_MAX_PACKET];
    size_t packet_length;
    size_t code_index = 0u;
    size_t written = 1u;
    uint8_t code = 1u;
    uint16_t crc;
    size_t i;

    if (arbitration_id > 0x7FFu || length > AFSMC_SERIAL_MAX_DATA
        || out_size < AFSMC_SERIAL_MAX_WIRE) {
        return 0u;
    }
    packet[0] = (uint8_t)(arbitration_id & 0xFFu);
    packet[1] = (uint8_t)(arbitration_id >> 8);
    packet[2] = length;
    if (length > 0u) {
        memcpy(&packet[3], data, length);
    }
    crc = afsmc_crc16_ccitt_false(packet, 3u + (size_t)length);
    packet[3u + length] = (uint8_t)(crc & 0xFFu);
    packet[4u + length] = (uint8_t)(crc >> 8);
    packet_length = 5u + (size_t)length;

    /* COBS: a packet shorter than 254 bytes needs no 0xFF block. */
    for (i = 0u; i < packet_length; i++) {
        if (packet[i] != 0u) {
            out[written++] = packet[i];
            code++;
        } else {
            out[code_index] = code;
            code_index = written++;
            code = 1u;
        }
    }
    out[code_index] = code;
    out[written++] = 0u;
    return written;
}

void afsmc_serial_decoder_init(struct afsmc_serial_decoder *decoder)
{
    memset(decoder, 0, sizeof(*decoder));
}

/* Decode the buffered packet into *frame: NULL when good, else the error counter to bump. */
static uint32_t *decode_packet(struct afsmc_serial_decoder *decoder,
                               struct afsmc_serial_frame *frame)
{
    uint8_t packet[AFSMC_SERIAL_MAX_PACKET];
    size_t length = 0u;
    size_t index = 0u;
    uint16_t received;
    uint16_t identifier;

    while (index < decoder->fill) {
        uint8_t code = decoder->buffer[index];
        size_t end = index + code;
        size_t j;

        if (end > decoder->fill) {
            return &decoder->cobs_errors;
        }
        for (j = index + 1u; j < end; j++) {
            if (length >= sizeof(packet)) {
                return &decoder->length_errors;
            }
            packet[length++] = decoder->buffer[j];
        }
        index = end;
        if (code != 0xFFu && index < decoder->fill) {
            if (length >= sizeof(packet)) {
                return &decoder->length_errors;
            }
            packet[length++] = 0u;
        }
    }
    if (length < 5u) {
        return &decoder->length_errors;
    }
    received = (uint16_t)(packet[length - 2u] | ((uint16_t)packet[length - 1u] << 8));
    if (received != afsmc_crc16_ccitt_false(packet, length - 2u)) {
        return &decoder->crc_errors;
    }
    if (packet[2] > AFSMC_SERIAL_MAX_DATA || length != 5u + (size_t)packet[2]) {
        return &decoder->length_errors;
    }
    identifier = (uint16_t)(packet[0] | ((uint16_t)packet[1] << 8));
    if (identifier > 0x7FFu) {
        return &decoder->id_errors;
    }
    frame->arbitration_id = identifier;
    frame->length = packet[2];
    memcpy(frame->data, &packet[3], packet[2]);
    return NULL;
}

bool afsmc_serial_decoder_feed(struct afsmc_serial_decoder *decoder,
                               uint8_t byte,
                               struct afsmc_serial_frame *frame)
{
    uint32_t *error;

    if (byte != 0u) {
        if (decoder->skipping) {
            decoder->dropped_bytes++;
        } else if (decoder->fill < sizeof(decoder->buffer)) {
            decoder->buffer[decoder->fill++] = byte;
        } else {
            decoder->overlong++;
            decoder->dropped_bytes += (uint32_t)decoder->fill + 1u;
            decoder->fill = 0u;
            decoder->skipping = true;
        }
        return false;
    }
    if (decoder->skipping) {
        decoder->skipping = false;
        return false;
    }
    if (decoder->fill == 0u) {
        return false; /* consecutive delimiters: idle fill */
    }
    error = decode_packet(decoder, frame);
    if (error != NULL) {
        (*error)++;
        decoder->dropped_bytes += (uint32_t)decoder->fill;
        decoder->fill = 0u;
        return false;
    }
    decoder->fill = 0u;
    decoder->frames++;
    return true;
}
