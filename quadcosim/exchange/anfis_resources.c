/* Reading trained ANFIS systems from the FMU's resources folder: see anfis_resources.h.
 *
 * The folder is the one the importer names (fmuResourceLocation, FMI 3.0's resourcePath), passed
 * on by the generic FMI layer; an importer that names none gets the folder found from the shared
 * library's own path (dladdr), which every importer that unpacks the FMU (fmpy, libcosim,
 * FMI4j) leaves at <fmu>/binaries/<platform>/.
 */
#define _GNU_SOURCE 1 /* dladdr */

#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "anfis_resources.h"

#if defined(__unix__) || defined(__APPLE__)
#include <dlfcn.h>
#define QCR_HAVE_DLADDR 1
#endif

#define QCR_MAX_FILE (4L * 1024L * 1024L)

#ifdef QCR_HAVE_DLADDR
static const char qcr_anchor = 0; /* any address inside this shared library */
#endif

int qcr_resources_dir(char *out, size_t size)
{
#ifdef QCR_HAVE_DLADDR
    Dl_info info;
    char path[4096];
    char *cut;
    if (!dladdr(&qcr_anchor, &info) || !info.dli_fname || strlen(info.dli_fname) >= sizeof path) return 0;
    strcpy(path, info.dli_fname);
    for (int k = 0; k < 3; k++) { /* strip <id>.so, <platform>, binaries */
        cut = strrchr(path, '/');
        if (!cut) return 0;
        *cut = '\0';
    }
    if (strlen(path) + sizeof "/resources" > size) return 0;
    snprintf(out, size, "%s/resources", path);
    return 1;
#else
    (void)out;
    (void)size;
    return 0;
#endif
}

/* ---- MATLAB .fis ------------------------------------------------------------------------ */

static const char *skip_space(const char *p)
{
    while (*p == ' ' || *p == '\t' || *p == '\r') p++;
    return p;
}

/* the value of key=value with the quotes of a 'string' removed, lower-cased, into out */
static void key_value(const char *line, char *key, size_t key_size, char *value, size_t value_size)
{
    const char *eq = strchr(line, '=');
    size_t k = 0, v = 0;
    const char *p;
    key[0] = value[0] = '\0';
    if (!eq) return;
    for (p = line; p < eq && k + 1 < key_size; p++)
        if (!isspace((unsigned char)*p)) key[k++] = *p;
    key[k] = '\0';
    for (p = eq + 1; *p && *p != '\n' && v + 1 < value_size; p++)
        if (!isspace((unsigned char)*p) && *p != '\'') value[v++] = (char)tolower((unsigned char)*p);
    value[v] = '\0';
}

/* numbers of "[a b c]" (spaces or commas) after the first '[' of s: how many were read (<= max) */
static int bracket_numbers(const char *s, double *out, int max)
{
    const char *p = strchr(s, '[');
    int k = 0;
    if (!p) return -1;
    p++;
    while (*p && *p != ']') {
        char *end;
        double x;
        p = skip_space(p);
        if (*p == ',') {
            p++;
            continue;
        }
        if (*p == ']') break;
        x = strtod(p, &end);
        if (end == p) return -1;
        if (k < max) out[k] = x;
        k++;
        p = end;
    }
    return *p == ']' ? k : -1;
}

enum { SEC_NONE, SEC_SYSTEM, SEC_INPUT1, SEC_INPUT2, SEC_OUTPUT1, SEC_RULES, SEC_OTHER };

int qcr_parse_fis(const char *text, int n, qcr_system *sys, char *msg, size_t msg_size)
{
    int section = SEC_NONE, lineno = 0, num_mfs[2] = {-1, -1}, num_rules = -1, n_out = -1;
    int have_mf[2][QC_ANFIS_MAX_MF] = {{0}}, have_rule[QC_ANFIS_MAX_MF][QC_ANFIS_MAX_MF] = {{0}};
    int have_out[QC_ANFIS_MAX_MF * QC_ANFIS_MAX_MF] = {0};
    double outs[QC_ANFIS_MAX_MF * QC_ANFIS_MAX_MF][3];
    int type_ok = 0, inputs_ok = 0, outputs_ok = 0;
    const char *p = text;
    char line[1024], key[64], value[256];
    while (*p) {
        size_t len = strcspn(p, "\n");
        const char *s;
        lineno++;
        if (len >= sizeof line) {
            snprintf(msg, msg_size, ".fis line %d is longer than %d characters", lineno, (int)sizeof line - 1);
            return 1;
        }
        memcpy(line, p, len);
        line[len] = '\0';
        p += len + (p[len] == '\n');
        s = skip_space(line);
        if (!*s || *s == '%' || *s == '#') continue;
        if (*s == '[') {
            section = strncmp(s, "[System]", 8) == 0    ? SEC_SYSTEM
                      : strncmp(s, "[Input1]", 8) == 0  ? SEC_INPUT1
                      : strncmp(s, "[Input2]", 8) == 0  ? SEC_INPUT2
                      : strncmp(s, "[Output1]", 9) == 0 ? SEC_OUTPUT1
                      : strncmp(s, "[Rules]", 7) == 0   ? SEC_RULES
                                                        : SEC_OTHER;
            if (section == SEC_OTHER) {
                snprintf(msg, msg_size, ".fis line %d: unexpected section %s (a 2-input, 1-output system has "
                         "[System], [Input1], [Input2], [Output1], [Rules])", lineno, s);
                return 1;
            }
            continue;
        }
        if (section == SEC_NONE) {
            snprintf(msg, msg_size, ".fis line %d: text before the first [Section]", lineno);
            return 1;
        }
        if (section == SEC_RULES) {
            long a, b, k, c;
            double w;
            char *end;
            a = strtol(s, &end, 10);
            b = strtol(end, &end, 10);
            end = (char *)skip_space(end);
            if (*end != ',') goto bad_rule;
            k = strtol(end + 1, &end, 10);
            end = (char *)skip_space(end);
            if (*end != '(') goto bad_rule;
            w = strtod(end + 1, &end);
            end = (char *)skip_space(end);
            if (*end != ')') goto bad_rule;
            end = (char *)skip_space(end + 1);
            if (*end != ':') goto bad_rule;
            c = strtol(end + 1, &end, 10);
            if (a < 1 || a > n || b < 1 || b > n || k < 1 || k > (long)n * n) {
                snprintf(msg, msg_size, ".fis line %d: rule indices out of range for %d MFs per input: %s",
                         lineno, n, s);
                return 1;
            }
            if (w != 1.0 || c != 1) {
                snprintf(msg, msg_size, ".fis line %d: ANFIS rules have weight 1 and the AND connective (1)",
                         lineno);
                return 1;
            }
            if (have_rule[a - 1][b - 1]) {
                snprintf(msg, msg_size, ".fis line %d: a second rule for antecedent (%ld, %ld)", lineno, a, b);
                return 1;
            }
            have_rule[a - 1][b - 1] = (int)k;
            continue;
        bad_rule:
            snprintf(msg, msg_size, ".fis line %d: rule not of the form 'i j, k (w) : c': %s", lineno, s);
            return 1;
        }
        if (strncmp(s, "MF", 2) == 0 && isdigit((unsigned char)s[2])) {
            char *end;
            long j = strtol(s + 2, &end, 10);
            double v[3];
            int count;
            const char *q1 = strchr(end, ':');
            const char *kind = q1 ? strchr(q1, '\'') : NULL;
            int gbell = kind && strncmp(kind, "'gbellmf'", 9) == 0, linear = kind && strncmp(kind, "'linear'", 8) == 0;
            count = bracket_numbers(end, v, 3);
            if (section == SEC_INPUT1 || section == SEC_INPUT2) {
                int i = section == SEC_INPUT2;
                if (!gbell || count != 3) {
                    snprintf(msg, msg_size, ".fis [Input%d] MF%ld: expected 'gbellmf',[a b c]", i + 1, j);
                    return 1;
                }
                if (j < 1 || j > n) {
                    snprintf(msg, msg_size, ".fis [Input%d]: MF%ld, but this FMU was built for %d MFs per input "
                             "(anfis.n_mf)", i + 1, j, n);
                    return 1;
                }
                memcpy(sys->premise[i][j - 1], v, sizeof v);
                have_mf[i][j - 1] = 1;
            } else if (section == SEC_OUTPUT1) {
                if (!linear || count != 3) {
                    snprintf(msg, msg_size, ".fis [Output1] MF%ld: expected 'linear',[p q r]", j);
                    return 1;
                }
                if (j < 1 || j > (long)n * n) {
                    snprintf(msg, msg_size, ".fis [Output1]: MF%ld, but %d MFs per input make %d rules", j, n, n * n);
                    return 1;
                }
                memcpy(outs[j - 1], v, sizeof v);
                have_out[j - 1] = 1;
            }
            continue;
        }
        if (!strchr(s, '=')) {
            snprintf(msg, msg_size, ".fis line %d: expected key=value, got %s", lineno, s);
            return 1;
        }
        key_value(s, key, sizeof key, value, sizeof value);
        if (section == SEC_SYSTEM) {
            if (strcmp(key, "Type") == 0) type_ok = strcmp(value, "sugeno") == 0;
            else if (strcmp(key, "NumInputs") == 0) inputs_ok = strcmp(value, "2") == 0;
            else if (strcmp(key, "NumOutputs") == 0) outputs_ok = strcmp(value, "1") == 0;
            else if (strcmp(key, "NumRules") == 0) num_rules = atoi(value);
            else if (strcmp(key, "AndMethod") == 0 && strcmp(value, "prod") != 0) {
                snprintf(msg, msg_size, ".fis [System]: AndMethod must be 'prod' for an ANFIS");
                return 1;
            } else if (strcmp(key, "DefuzzMethod") == 0 && strcmp(value, "wtaver") != 0) {
                snprintf(msg, msg_size, ".fis [System]: DefuzzMethod must be 'wtaver' for an ANFIS");
                return 1;
            }
        } else if ((section == SEC_INPUT1 || section == SEC_INPUT2) && strcmp(key, "NumMFs") == 0) {
            num_mfs[section == SEC_INPUT2] = atoi(value);
        } else if (section == SEC_OUTPUT1 && strcmp(key, "NumMFs") == 0) {
            n_out = atoi(value);
        }
    }
    if (!type_ok || !inputs_ok || !outputs_ok) {
        snprintf(msg, msg_size, ".fis [System]: needs Type='sugeno', NumInputs=2, NumOutputs=1");
        return 1;
    }
    for (int i = 0; i < 2; i++) {
        if (num_mfs[i] != n) {
            snprintf(msg, msg_size, ".fis [Input%d]: NumMFs=%d, but this FMU was built for %d MFs per input "
                     "(anfis.n_mf); its variable table cannot hold another size", i + 1, num_mfs[i], n);
            return 1;
        }
        for (int j = 0; j < n; j++)
            if (!have_mf[i][j]) {
                snprintf(msg, msg_size, ".fis [Input%d]: MF%d is missing", i + 1, j + 1);
                return 1;
            }
    }
    if (num_rules != n * n || n_out != n * n) {
        snprintf(msg, msg_size, ".fis: NumRules=%d and [Output1] NumMFs=%d, but a grid of %dx%d MFs has %d rules",
                 num_rules, n_out, n, n, n * n);
        return 1;
    }
    for (int k = 0; k < n * n; k++)
        if (!have_out[k]) {
            snprintf(msg, msg_size, ".fis [Output1]: MF%d is missing", k + 1);
            return 1;
        }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            if (!have_rule[i][j]) {
                snprintf(msg, msg_size, ".fis [Rules]: every one of the %d antecedent pairs needs exactly one rule; "
                         "(%d, %d) has none", n * n, i + 1, j + 1);
                return 1;
            }
            memcpy(sys->consequent[i][j], outs[have_rule[i][j] - 1], sizeof outs[0]);
        }
    return 0;
}

/* ---- quadcosim JSON ----------------------------------------------------------------------- */

/* the numbers of the array that follows "key" (searched from `from`): how many (<= max read),
 * -1 when the key or a well-formed array of numbers is missing */
static int json_numbers(const char *from, const char *key, double *out, int max)
{
    const char *p = strstr(from, key);
    int depth = 0, k = 0;
    if (!p) return -1;
    p = strchr(p + strlen(key), '[');
    if (!p) return -1;
    do {
        if (*p == '[') {
            depth++;
            p++;
        } else if (*p == ']') {
            depth--;
            p++;
        } else if (*p == ',' || isspace((unsigned char)*p)) {
            p++;
        } else if (*p == '-' || *p == '+' || *p == '.' || isdigit((unsigned char)*p)) {
            char *end;
            double x = strtod(p, &end);
            if (end == p) return -1;
            if (k < max) out[k] = x;
            k++;
            p = end;
        } else {
            return -1;
        }
    } while (depth > 0 && *p);
    return depth == 0 ? k : -1;
}

int qcr_parse_json(const char *text, int n, qcr_system *sys, char *msg, size_t msg_size)
{
    enum { MAXP = 2 * QC_ANFIS_MAX_MF * 3, MAXC = QC_ANFIS_MAX_MF * QC_ANFIS_MAX_MF * 3 };
    double pv[MAXP], cv[MAXC];
    const char *premise, *consequent, *fmt = strstr(text, "\"format\"");
    int np, nc;
    if (!fmt || !strstr(fmt, "\"quadcosim-anfis\"")) {
        snprintf(msg, msg_size, "JSON: field \"format\" must be \"quadcosim-anfis\" (quadcosim.controller.laws.fis_io)");
        return 1;
    }
    premise = strstr(text, "\"premise\"");
    consequent = strstr(text, "\"consequent\"");
    if (!premise || !consequent) {
        snprintf(msg, msg_size, "JSON: fields \"premise\" and \"consequent\" are needed");
        return 1;
    }
    np = json_numbers(premise, "\"values\"", pv, MAXP);
    nc = json_numbers(consequent, "\"values\"", cv, MAXC);
    if (np < 0 || nc < 0) {
        snprintf(msg, msg_size, "JSON: \"premise\".\"values\" and \"consequent\".\"values\" must be arrays of numbers");
        return 1;
    }
    if (np != 2 * n * 3) {
        snprintf(msg, msg_size, "JSON: the premise holds %d numbers (%d MFs per input), but this FMU was built for "
                 "%d MFs per input (anfis.n_mf); its variable table cannot hold another size", np, np / 6, n);
        return 1;
    }
    if (nc != n * n * 3) {
        snprintf(msg, msg_size, "JSON: the consequent holds %d numbers; %d MFs per input need %d rules of 3",
                 nc, n, n * n);
        return 1;
    }
    for (int i = 0; i < 2; i++)
        for (int j = 0; j < n; j++)
            for (int k = 0; k < 3; k++) sys->premise[i][j][k] = pv[(i * n + j) * 3 + k];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            for (int k = 0; k < 3; k++) sys->consequent[i][j][k] = cv[(i * n + j) * 3 + k];
    return 0;
}

/* ---- files --------------------------------------------------------------------------------- */

/* the file's text (malloc'ed, NUL-terminated), or NULL with errno-like status: *missing = 1 when
 * it does not exist */
static char *read_text(const char *path, int *missing, char *msg, size_t msg_size)
{
    FILE *f = fopen(path, "rb");
    long size;
    char *buf;
    *missing = 0;
    if (!f) {
        *missing = 1;
        return NULL;
    }
    if (fseek(f, 0, SEEK_END) != 0 || (size = ftell(f)) < 0 || size > QCR_MAX_FILE || fseek(f, 0, SEEK_SET) != 0) {
        fclose(f);
        snprintf(msg, msg_size, "%s: unreadable or larger than %ld bytes", path, QCR_MAX_FILE);
        return NULL;
    }
    buf = (char *)malloc((size_t)size + 1);
    if (!buf) {
        fclose(f);
        snprintf(msg, msg_size, "%s: out of memory", path);
        return NULL;
    }
    if (fread(buf, 1, (size_t)size, f) != (size_t)size) {
        fclose(f);
        free(buf);
        snprintf(msg, msg_size, "%s: read error", path);
        return NULL;
    }
    fclose(f);
    buf[size] = '\0';
    return buf;
}

int qcr_load(const char *dir, const char *channel, int n, qcr_system *sys, char *msg, size_t msg_size)
{
    char fis[4200], json[4200], why[400];
    char *text_fis, *text_json;
    int miss_fis, miss_json, rc, is_fis;
    snprintf(fis, sizeof fis, "%s/anfis_%s.fis", dir, channel);
    snprintf(json, sizeof json, "%s/anfis_%s.json", dir, channel);
    msg[0] = why[0] = '\0';
    text_fis = read_text(fis, &miss_fis, msg, msg_size);
    if (!text_fis && !miss_fis) return -1;
    text_json = read_text(json, &miss_json, msg, msg_size);
    if (!text_json && !miss_json) {
        free(text_fis);
        return -1;
    }
    if (text_fis && text_json) {
        free(text_fis);
        free(text_json);
        snprintf(msg, msg_size, "resources hold both anfis_%s.fis and anfis_%s.json: keep one", channel, channel);
        return -1;
    }
    if (!text_fis && !text_json) return 0;
    is_fis = text_fis != NULL;
    rc = is_fis ? qcr_parse_fis(text_fis, n, sys, why, sizeof why) : qcr_parse_json(text_json, n, sys, why, sizeof why);
    free(text_fis);
    free(text_json);
    if (rc) {
        snprintf(msg, msg_size, "resources/anfis_%s.%s: %s", channel, is_fis ? "fis" : "json", why);
        return -1;
    }
    return 1;
}
