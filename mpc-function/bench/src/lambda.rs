//! What a request costs on AWS Lambda, from its CPU time.

/// AWS Lambda's price per GB-second (x86, us-east-1, first tier) and per request.
const LAMBDA_USD_PER_GB_S: f64 = 0.000_016_666_7;
const LAMBDA_USD_PER_REQUEST: f64 = 0.20 / 1e6;
/// Memory size assumed: 1769 MB, the smallest with one full vCPU, so that a request's
/// billed duration is its CPU time (horizons solved one after another on that vCPU).
const LAMBDA_MEMORY_MB: f64 = 1769.0;

/// The Lambda cost of requests that take `cpu_ms` of CPU each: billed duration is the CPU
/// time rounded up to whole milliseconds on a 1769 MB function (one vCPU), at the x86
/// us-east-1 price, per million requests and per controller-hour at the rate of a
/// controller with sample time `dt_s` seconds (one request per sample: 3600 / `dt_s`
/// requests). Network and cold starts are not included.
pub fn cost(cpu_ms: f64, dt_s: f64) -> String {
    let billed_ms = cpu_ms.ceil().max(1.0);
    let per_request =
        billed_ms / 1e3 * LAMBDA_MEMORY_MB / 1024.0 * LAMBDA_USD_PER_GB_S + LAMBDA_USD_PER_REQUEST;
    let requests_per_hour = (3600.0 / dt_s).round();
    // The rate as a short decimal (33.333 Hz for dt_s = 0.03, not 33.333333333333336).
    let hz = (1e3 / dt_s).round() / 1e3;
    format!(
        "AWS Lambda (x86 us-east-1, ${LAMBDA_USD_PER_GB_S}/GB-s + ${:.2}/1M requests, {LAMBDA_MEMORY_MB} MB = 1 vCPU, billed = CPU time rounded up to {billed_ms} ms): ${:.2} per million requests, ${:.4} per controller-hour at {hz} Hz",
        LAMBDA_USD_PER_REQUEST * 1e6,
        per_request * 1e6,
        per_request * requests_per_hour
    )
}

#[cfg(test)]
mod tests {
    use super::cost;

    #[test]
    fn the_printed_prices_and_rate_are_the_constants_and_the_sample_time() {
        // 1 ms on 1769 MB: 1769 / 1024 GB-ms at the GB-s price, plus the request price.
        let per_request = 1e-3 * 1769.0 / 1024.0 * 0.000_016_666_7 + 0.20 / 1e6;
        let text = cost(0.4, 0.05);
        assert!(
            text.contains("$0.0000166667/GB-s + $0.20/1M requests"),
            "{text}"
        );
        assert!(text.contains("rounded up to 1 ms"), "{text}");
        assert!(
            text.contains(&format!("${:.2} per million requests", per_request * 1e6)),
            "{text}"
        );
        assert!(
            text.contains(&format!(
                "${:.4} per controller-hour at 20 Hz",
                per_request * 72_000.0
            )),
            "{text}"
        );
        // A 10 Hz controller sends half as many requests an hour.
        let slow = cost(0.4, 0.1);
        assert!(
            slow.contains(&format!(
                "${:.4} per controller-hour at 10 Hz",
                per_request * 36_000.0
            )),
            "{slow}"
        );
        assert!(cost(2.5, 0.05).contains("rounded up to 3 ms"));
    }
}
