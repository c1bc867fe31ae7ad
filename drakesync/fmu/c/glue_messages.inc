/* --- messages ------------------------------------------------------------ */

static void say(Instance *in, int status, const char *format, ...)
    __attribute__((format(printf, 3, 4)));

static void say(Instance *in, int status, const char *format, ...)
{
    if (!in->log || (status == ST_OK && !in->logging_on))
        return;
    char message[MESSAGE_MAX];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    in->log(in->owner, status, message);
}

/* Python's repr of a float (the scenario loader's messages show values so):
   the shortest digits that read back, fixed notation for exponents in
   [-4, 16) with at least one decimal, else d.ddde±XX. */
static const char *repr(double x, char *buf, size_t size)
{
    if (isnan(x))
        return "nan";
    if (isinf(x))
        return x > 0 ? "inf" : "-inf";
    char digits[40];
    int precision = 1;
    for (; precision < 17; precision++) {
        snprintf(digits, sizeof digits, "%.*e", precision - 1, x);
        if (strtod(digits, NULL) == x)
            break;
    }
    snprintf(digits, sizeof digits, "%.*e", precision - 1, x);
    const int exponent = atoi(strchr(digits, 'e') + 1);
    if (exponent < -4 || exponent >= 16) {
        char *e = strchr(digits, 'e');
        const int sign = exponent < 0;
        snprintf(buf, size, "%.*se%c%02d", (int)(e - digits) & 31, digits, sign ? '-' : '+',
                 (sign ? -exponent : exponent) % 1000);
    } else {
        int decimals = precision - 1 - exponent;
        snprintf(buf, size, "%.*f", decimals > 0 ? decimals : 1, x);
    }
    return buf;
}

/* limits.format_size: "1.5 GiB", "320 MiB", "12 KiB", "800 B". */
static const char *format_size(double bytes, char *buf, size_t size)
{
    static const char *const units[] = {"TiB", "GiB", "MiB", "KiB"};
    for (int k = 0; k < 4; k++) {
        const double unit = ldexp(1.0, 10 * (4 - k));
        if (bytes >= unit) {
            snprintf(buf, size, "%.3g %s", bytes / unit, units[k]);
            return buf;
        }
    }
    snprintf(buf, size, "%.0f B", bytes);
    return buf;
}

/* limits.parse_size of $DRAKESYNC_MEMORY_LIMIT; -1 where it does not parse. */
static double parse_size(const char *text)
{
    static const struct { const char *name; double bytes; } units[] = {
        {"", 1}, {"b", 1}, {"kb", 1e3}, {"mb", 1e6}, {"gb", 1e9}, {"tb", 1e12},
        {"kib", 1024.0}, {"mib", 1048576.0}, {"gib", 1073741824.0}, {"tib", 1099511627776.0}};
    char *end;
    errno = 0;
    const double number = strtod(text, &end);
    if (end == text || errno || number < 0 || !isfinite(number))
        return -1;
    while (isspace((unsigned char)*end))
        end++;
    char unit[8] = {0};
    size_t k = 0;
    for (; isalpha((unsigned char)end[k]) && k < sizeof unit - 1; k++)
        unit[k] = (char)tolower((unsigned char)end[k]);
    for (const char *rest = end + k; *rest; rest++)
        if (!isspace((unsigned char)*rest))
            return -1;
    for (size_t u = 0; u < sizeof units / sizeof units[0]; u++)
        if (strcmp(unit, units[u].name) == 0)
            return floor(number * units[u].bytes);
    return -1;
}

