/* Trained ANFIS systems read from an FMU's resources folder (plain C99 plus dladdr).
 *
 * A user replaces the controller FMU's shipped systems by putting anfis_roll, anfis_pitch and
 * anfis_yaw files into the FMU's resources/ folder, each either MATLAB .fis text (as
 * quadcosim.controller.laws.fis_io writes it and MATLAB's writefis does) or the package's own
 * JSON (format "quadcosim-anfis", version 1). Both describe a two-input first-order Sugeno
 * system on a grid of generalised-bell MFs: premise (a, b, c) of 1 / (1 + |(x - c)/a|^(2b))
 * per input and MF, consequent (p, q, r) of f = p*x1 + q*x2 + r per rule (i, j).
 */
#ifndef QC_ANFIS_RESOURCES_H
#define QC_ANFIS_RESOURCES_H

#include <stddef.h>

#include "cascade.h"

typedef struct {
    double premise[2][QC_ANFIS_MAX_MF][3];                  /* input, MF: a, b, c */
    double consequent[QC_ANFIS_MAX_MF][QC_ANFIS_MAX_MF][3]; /* MF i of input 1, MF j of input 2: p, q, r */
} qcr_system;

/* The resources folder of the FMU whose binary holds this code ("<fmu>/resources", found from
 * the shared library's own path: <fmu>/binaries/<platform>/<id>.so). 1 when found, else 0. */
int qcr_resources_dir(char *out, size_t size);

/* Parse MATLAB .fis text / quadcosim JSON text of a system with n MFs per input into sys.
 * 0 on success, else 1 with a message (a system of another size names its size). */
int qcr_parse_fis(const char *text, int n, qcr_system *sys, char *msg, size_t msg_size);
int qcr_parse_json(const char *text, int n, qcr_system *sys, char *msg, size_t msg_size);

/* Load dir/anfis_<channel>.fis or dir/anfis_<channel>.json (not both) into sys.
 * Returns 0 when neither file exists, 1 when one was read, -1 on an error (message). */
int qcr_load(const char *dir, const char *channel, int n, qcr_system *sys, char *msg, size_t msg_size);

#endif
