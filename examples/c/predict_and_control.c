/*
 * predict_and_control: the C ABI of tme (crates/tme-capi/include/tme.h) end to end.
 *
 *   predict_and_control MODEL INPUTS CONFIG
 *
 * MODEL  a tme model file (format v1), e.g. written by `model.save(path)` in Python;
 * INPUTS a text file of numbers separated by white space ("-" for stdin), read as rows
 *        of n_inputs values (one sample each, flattened in C order); "nan" and "inf"
 *        are read as such, to show the error paths;
 * CONFIG a JSON control configuration (docs/control.md) for the same model.
 *
 * It predicts every row with a TmePredictor loaded from the path, then runs a
 * TmeController built from the model's bytes and the configuration over the rows as
 * frames, with contact reported from the middle row on. Output, one line each, numbers
 * with %.17g (they read back to the same double):
 *
 *   predictor N_INPUTS N_OUTPUTS
 *   predict ROW CODE [Y_0 ... Y_{n_outputs-1}]       (values only when CODE is 0)
 *   step ROW CODE ARM_VELOCITY HAND_RATE HAND_POSTURE HOLD VALID FLAGS
 *
 * Error messages go to stderr. Exit status 0 when every call behaved as documented
 * (a row with NaN or inf gives TME_E_NON_FINITE and, for a step, the safe command), 1
 * otherwise, 2 for a usage or file error.
 */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tme.h"

/* The whole of a file (or stdin for "-") as a NUL-terminated buffer; NULL on error. */
static char *read_all(const char *path, size_t *len_out) {
    FILE *f = strcmp(path, "-") == 0 ? stdin : fopen(path, "rb");
    if (f == NULL) {
        fprintf(stderr, "%s: %s\n", path, strerror(errno));
        return NULL;
    }
    size_t cap = 4096, len = 0;
    char *buf = malloc(cap);
    while (buf != NULL) {
        size_t n = fread(buf + len, 1, cap - len - 1, f);
        len += n;
        if (n == 0) {
            break;
        }
        if (len + 1 == cap) {
            char *bigger = realloc(buf, cap * 2);
            if (bigger == NULL) {
                free(buf);
                buf = NULL;
                break;
            }
            buf = bigger;
            cap *= 2;
        }
    }
    int failed = buf == NULL || ferror(f);
    if (f != stdin) {
        fclose(f);
    }
    if (failed) {
        fprintf(stderr, "%s: cannot read\n", path);
        free(buf);
        return NULL;
    }
    buf[len] = '\0';
    *len_out = len;
    return buf;
}

/* The numbers of a text, in a new array; NULL (and a message) on a bad token. */
static double *parse_numbers(char *text, size_t *count) {
    size_t cap = 64, n = 0;
    double *values = malloc(cap * sizeof *values);
    char *p = text;
    while (values != NULL) {
        while (*p == ' ' || *p == '\t' || *p == '\n' || *p == '\r') {
            p++;
        }
        if (*p == '\0') {
            break;
        }
        char *end = NULL;
        double v = strtod(p, &end);
        if (end == p) {
            fprintf(stderr, "inputs: not a number at \"%.20s\"\n", p);
            free(values);
            return NULL;
        }
        p = end;
        if (n == cap) {
            double *bigger = realloc(values, 2 * cap * sizeof *values);
            if (bigger == NULL) {
                free(values);
                return NULL;
            }
            values = bigger;
            cap *= 2;
        }
        values[n++] = v;
    }
    *count = n;
    return values;
}

static int row_is_finite(const double *x, size_t n) {
    for (size_t i = 0; i < n; i++) {
        if (x[i] != x[i] || x[i] - x[i] != 0.0) {
            return 0;
        }
    }
    return 1;
}

int main(int argc, char **argv) {
    if (argc != 4) {
        fprintf(stderr, "usage: %s MODEL INPUTS CONFIG\n", argv[0]);
        return 2;
    }
    int status = 0;
    TmePredictor *predictor = NULL;
    TmeController *controller = NULL;
    char *model_bytes = NULL, *input_text = NULL, *config = NULL;
    double *inputs = NULL, *y = NULL;
    size_t model_len = 0, input_len = 0, config_len = 0, n_values = 0;

    /* 1. A predictor from the path. */
    int32_t rc = tme_predictor_load(argv[1], &predictor);
    if (rc != TME_OK) {
        fprintf(stderr, "tme_predictor_load: %d: %s\n", rc, tme_last_error_message());
        status = 2;
        goto done;
    }
    size_t n_inputs = tme_predictor_n_inputs(predictor);
    size_t n_outputs = tme_predictor_n_outputs(predictor);
    printf("predictor %zu %zu\n", n_inputs, n_outputs);

    input_text = read_all(argv[2], &input_len);
    if (input_text == NULL) {
        status = 2;
        goto done;
    }
    inputs = parse_numbers(input_text, &n_values);
    if (inputs == NULL || n_values == 0 || n_values % n_inputs != 0) {
        fprintf(stderr, "inputs: expected a non-zero multiple of %zu numbers, found %zu\n",
                n_inputs, n_values);
        status = 2;
        goto done;
    }
    size_t n_rows = n_values / n_inputs;

    /* 2. Predict every row into one buffer, reused. */
    y = malloc(n_outputs * sizeof *y);
    if (y == NULL) {
        status = 2;
        goto done;
    }
    for (size_t r = 0; r < n_rows; r++) {
        const double *x = inputs + r * n_inputs;
        rc = tme_predictor_predict(predictor, x, n_inputs, y, n_outputs);
        printf("predict %zu %d", r, rc);
        if (rc == TME_OK) {
            for (size_t j = 0; j < n_outputs; j++) {
                printf(" %.17g", y[j]);
            }
        } else {
            fprintf(stderr, "predict row %zu: %d: %s\n", r, rc, tme_last_error_message());
        }
        printf("\n");
        int expected = row_is_finite(x, n_inputs) ? TME_OK : TME_E_NON_FINITE;
        if (rc != expected) {
            fprintf(stderr, "predict row %zu: expected code %d, found %d\n", r, expected, rc);
            status = 1;
        }
    }
    /* A wrong length is an error code, never a read past the buffer. */
    rc = tme_predictor_predict(predictor, inputs, n_inputs - 1, y, n_outputs);
    if (rc != TME_E_LENGTH) {
        fprintf(stderr, "a short sample: expected TME_E_LENGTH, found %d\n", rc);
        status = 1;
    }

    /* 3. A controller from the model's bytes and the configuration's text. */
    model_bytes = read_all(argv[1], &model_len);
    config = read_all(argv[3], &config_len);
    if (model_bytes == NULL || config == NULL) {
        status = 2;
        goto done;
    }
    rc = tme_controller_new((const uint8_t *)model_bytes, model_len, config, &controller);
    if (rc != TME_OK) {
        fprintf(stderr, "tme_controller_new: %d: %s\n", rc, tme_last_error_message());
        status = 2;
        goto done;
    }
    for (size_t r = 0; r < n_rows; r++) {
        const double *frame = inputs + r * n_inputs;
        int32_t contact = 2 * r >= n_rows;
        TmeCommand cmd;
        rc = tme_controller_step(controller, frame, n_inputs, contact, &cmd);
        /* Whatever rc says, cmd is a command to send (the safe one when valid == 0). */
        printf("step %zu %d %.17g %.17g %.17g %d %d %u\n", r, rc, cmd.arm_velocity,
               cmd.hand_rate, cmd.hand_posture, cmd.hold, cmd.valid, cmd.flags);
        if (rc != TME_OK) {
            fprintf(stderr, "step %zu: %d: %s\n", r, rc, tme_last_error_message());
        }
        int finite = row_is_finite(frame, n_inputs);
        if (rc != (finite ? TME_OK : TME_E_NON_FINITE) || cmd.valid != (rc == TME_OK) ||
            (!cmd.valid && (cmd.arm_velocity != 0.0 || cmd.hand_rate != 0.0))) {
            fprintf(stderr, "step %zu: code %d with valid %d is not documented\n", r, rc,
                    cmd.valid);
            status = 1;
        }
    }
    /* A NULL frame: an error code, and still the safe command. */
    TmeCommand safe;
    rc = tme_controller_step(controller, NULL, n_inputs, 0, &safe);
    if (rc != TME_E_NULL || safe.valid != 0 || safe.arm_velocity != 0.0) {
        fprintf(stderr, "a NULL frame: expected TME_E_NULL and the safe command\n");
        status = 1;
    }

done:
    tme_controller_free(controller);
    tme_predictor_free(predictor);
    free(y);
    free(inputs);
    free(input_text);
    free(model_bytes);
    free(config);
    return status;
}
