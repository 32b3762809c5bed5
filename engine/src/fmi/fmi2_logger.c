/* FMI 2.0's logger is variadic (printf-style), which stable Rust cannot define: this formats
 * the message and hands it to laneplay's Rust side (engine/src/fmi/fmi2.rs). */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

void laneplay_fmi2_log(void *env, int status, const char *category, const char *message);

void laneplay_fmi2_logger(void *env, const char *instance, int status, const char *category,
                          const char *message, ...) {
    (void)instance;
    char small[1024];
    va_list args;
    if (!message) {
        laneplay_fmi2_log(env, status, category, "");
        return;
    }
    va_start(args, message);
    int n = vsnprintf(small, sizeof small, message, args);
    va_end(args);
    if (n < 0) {
        laneplay_fmi2_log(env, status, category, message);
        return;
    }
    if ((size_t)n < sizeof small) {
        laneplay_fmi2_log(env, status, category, small);
        return;
    }
    char *big = malloc((size_t)n + 1);
    if (!big) {
        laneplay_fmi2_log(env, status, category, small);
        return;
    }
    va_start(args, message);
    vsnprintf(big, (size_t)n + 1, message, args);
    va_end(args);
    laneplay_fmi2_log(env, status, category, big);
    free(big);
}
