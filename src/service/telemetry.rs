//! Logging and tracing: `tracing` to stderr (text or JSON), and the spans exported as
//! the OpenTelemetry environment variables ask:
//! - `OTEL_TRACES_EXPORTER`: a comma-separated list of `otlp`, `console` (the spans printed
//!   to stdout) and `none`. Unset, spans go out over OTLP when an endpoint is set
//!   (`OTEL_EXPORTER_OTLP_ENDPOINT` or `OTEL_EXPORTER_OTLP_TRACES_ENDPOINT`), else nowhere.
//! - `OTEL_EXPORTER_OTLP_TRACES_PROTOCOL`, else `OTEL_EXPORTER_OTLP_PROTOCOL`: `grpc`
//!   (the default) or `http/protobuf`.
//!
//! The other standard `OTEL_*` variables configure the exporter and the resource. A value
//! the service cannot honour stops it at start with an error naming the variable.

use super::server::LogFormat;
use opentelemetry::trace::TracerProvider as _;
use opentelemetry_sdk::Resource;
use opentelemetry_sdk::trace::SdkTracerProvider;
use std::io::IsTerminal;
use tracing_subscriber::EnvFilter;
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;

/// Keeps the exporter alive; [`Telemetry::shutdown`] flushes the spans not yet sent.
pub struct Telemetry {
    provider: Option<SdkTracerProvider>,
    sinks: Vec<SpanSink>,
}

/// Errors setting up telemetry.
#[derive(Debug, thiserror::Error)]
pub enum TelemetryError {
    /// The OTLP exporter could not be built.
    #[error("OTLP exporter: {0}")]
    Exporter(String),
    /// An `OTEL_*` variable has a value the service does not support.
    #[error("{variable}={value:?}: {expected}")]
    Setting {
        /// The variable.
        variable: &'static str,
        /// Its value.
        value: String,
        /// What it may be.
        expected: &'static str,
    },
    /// A global subscriber was already set.
    #[error("tracing subscriber: {0}")]
    Subscriber(String),
}

/// How OTLP spans are sent.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OtlpProtocol {
    /// OTLP/gRPC (port 4317 by default).
    Grpc,
    /// OTLP/HTTP with protobuf bodies (port 4318, path `/v1/traces`).
    HttpProtobuf,
}

/// One place spans go to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SpanSink {
    /// An OTLP receiver.
    Otlp(OtlpProtocol),
    /// Printed to stdout as they end.
    Console,
}

/// Where spans go, from the environment as `var` reads it (see the module's doc).
pub fn span_sinks(var: impl Fn(&str) -> Option<String>) -> Result<Vec<SpanSink>, TelemetryError> {
    let set = |name: &str| var(name).filter(|v| !v.trim().is_empty());
    let protocol = || -> Result<OtlpProtocol, TelemetryError> {
        let (variable, value) = match set("OTEL_EXPORTER_OTLP_TRACES_PROTOCOL") {
            Some(v) => ("OTEL_EXPORTER_OTLP_TRACES_PROTOCOL", v),
            None => match set("OTEL_EXPORTER_OTLP_PROTOCOL") {
                Some(v) => ("OTEL_EXPORTER_OTLP_PROTOCOL", v),
                None => return Ok(OtlpProtocol::Grpc),
            },
        };
        match value.trim() {
            "grpc" => Ok(OtlpProtocol::Grpc),
            "http/protobuf" => Ok(OtlpProtocol::HttpProtobuf),
            _ => Err(TelemetryError::Setting {
                variable,
                value,
                expected: "grpc or http/protobuf (http/json is not supported)",
            }),
        }
    };
    let Some(list) = set("OTEL_TRACES_EXPORTER") else {
        let endpoint = set("OTEL_EXPORTER_OTLP_ENDPOINT")
            .or_else(|| set("OTEL_EXPORTER_OTLP_TRACES_ENDPOINT"))
            .is_some();
        return Ok(if endpoint {
            vec![SpanSink::Otlp(protocol()?)]
        } else {
            Vec::new()
        });
    };
    let mut sinks = Vec::new();
    for name in list.split(',').map(str::trim) {
        let sink = match name {
            "otlp" => SpanSink::Otlp(protocol()?),
            "console" => SpanSink::Console,
            "none" => continue,
            _ => {
                return Err(TelemetryError::Setting {
                    variable: "OTEL_TRACES_EXPORTER",
                    value: list.clone(),
                    expected: "a comma-separated list of otlp, console and none",
                });
            }
        };
        if !sinks.contains(&sink) {
            sinks.push(sink);
        }
    }
    Ok(sinks)
}

/// The OTLP span exporter for `protocol`, configured by the `OTEL_EXPORTER_OTLP_*`
/// variables.
fn otlp_exporter(
    protocol: OtlpProtocol,
) -> Result<opentelemetry_otlp::SpanExporter, TelemetryError> {
    use opentelemetry_otlp::WithExportConfig;
    let built = match protocol {
        OtlpProtocol::Grpc => opentelemetry_otlp::SpanExporter::builder()
            .with_tonic()
            .build(),
        // The blocking HTTP client must not be built on a runtime thread.
        OtlpProtocol::HttpProtobuf => std::thread::spawn(|| {
            opentelemetry_otlp::SpanExporter::builder()
                .with_http()
                .with_protocol(opentelemetry_otlp::Protocol::HttpBinary)
                .build()
        })
        .join()
        .map_err(|_| TelemetryError::Exporter("the OTLP/HTTP exporter panicked".into()))?,
    };
    built.map_err(|e| TelemetryError::Exporter(e.to_string()))
}

/// The trace id of a span, formatted (hex, or `-` when spans are not exported) only
/// when a log line that carries it is written: a frame whose line is filtered out pays
/// nothing.
pub struct TraceId<'a>(pub &'a tracing::Span);

impl std::fmt::Display for TraceId<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        use opentelemetry::trace::TraceContextExt;
        use tracing_opentelemetry::OpenTelemetrySpanExt;
        let id = self.0.context().span().span_context().trace_id();
        if id == opentelemetry::trace::TraceId::INVALID {
            f.write_str("-")
        } else {
            write!(f, "{id}")
        }
    }
}

/// Installs the global subscriber. Must run inside a Tokio runtime (the exporter needs
/// one). The log level comes from `RUST_LOG` (default `info`).
pub fn init(format: LogFormat) -> Result<Telemetry, TelemetryError> {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let sinks = span_sinks(|v| std::env::var(v).ok())?;
    // The OTLP/HTTP client looks for rustls' process default when it has TLS.
    super::install_crypto_provider();
    let provider = if sinks.is_empty() {
        None
    } else {
        let mut resource = Resource::builder();
        if std::env::var("OTEL_SERVICE_NAME").is_err() {
            resource = resource.with_service_name("rowguard");
        }
        let mut builder = SdkTracerProvider::builder().with_resource(resource.build());
        for &sink in &sinks {
            builder = match sink {
                SpanSink::Otlp(protocol) => builder.with_batch_exporter(otlp_exporter(protocol)?),
                SpanSink::Console => {
                    builder.with_simple_exporter(opentelemetry_stdout::SpanExporter::default())
                }
            };
        }
        Some(builder.build())
    };
    let otel = provider
        .as_ref()
        .map(|p| tracing_opentelemetry::layer().with_tracer(p.tracer("rowguard")));
    let registry = tracing_subscriber::registry().with(filter).with(otel);
    let result = match format {
        LogFormat::Text => registry
            .with(
                tracing_subscriber::fmt::layer()
                    .with_ansi(std::io::stderr().is_terminal())
                    .with_writer(std::io::stderr),
            )
            .try_init(),
        LogFormat::Json => registry
            .with(
                tracing_subscriber::fmt::layer()
                    .json()
                    .with_writer(std::io::stderr),
            )
            .try_init(),
    };
    result.map_err(|e| TelemetryError::Subscriber(e.to_string()))?;
    Ok(Telemetry { provider, sinks })
}

impl Telemetry {
    /// Where spans go (none: they are not exported).
    pub fn sinks(&self) -> &[SpanSink] {
        &self.sinks
    }

    /// Flushes and stops the exporter (blocks up to its export timeout).
    pub fn shutdown(self) {
        if let Some(p) = self.provider {
            let _ = p.force_flush();
            let _ = p.shutdown();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sinks(vars: &[(&str, &str)]) -> Result<Vec<SpanSink>, TelemetryError> {
        span_sinks(|name| {
            vars.iter()
                .find(|(k, _)| *k == name)
                .map(|(_, v)| v.to_string())
        })
    }

    #[test]
    fn the_exporter_variables_are_honoured() {
        assert_eq!(sinks(&[]).unwrap(), vec![]);
        let endpoint = ("OTEL_EXPORTER_OTLP_ENDPOINT", "http://127.0.0.1:4317");
        assert_eq!(
            sinks(&[endpoint]).unwrap(),
            vec![SpanSink::Otlp(OtlpProtocol::Grpc)]
        );
        assert_eq!(
            sinks(&[endpoint, ("OTEL_TRACES_EXPORTER", "none")]).unwrap(),
            vec![]
        );
        assert_eq!(
            sinks(&[("OTEL_TRACES_EXPORTER", "console")]).unwrap(),
            vec![SpanSink::Console]
        );
        assert_eq!(
            sinks(&[
                ("OTEL_TRACES_EXPORTER", "otlp, console"),
                ("OTEL_EXPORTER_OTLP_PROTOCOL", "grpc"),
                ("OTEL_EXPORTER_OTLP_TRACES_PROTOCOL", "http/protobuf"),
            ])
            .unwrap(),
            vec![
                SpanSink::Otlp(OtlpProtocol::HttpProtobuf),
                SpanSink::Console
            ]
        );
    }

    #[test]
    fn an_unsupported_value_is_refused_by_name() {
        let e = sinks(&[("OTEL_TRACES_EXPORTER", "zipkin")]).unwrap_err();
        assert!(e.to_string().contains("OTEL_TRACES_EXPORTER"), "{e}");
        let e = sinks(&[
            ("OTEL_TRACES_EXPORTER", "otlp"),
            ("OTEL_EXPORTER_OTLP_PROTOCOL", "http/json"),
        ])
        .unwrap_err();
        assert!(
            e.to_string()
                .contains("OTEL_EXPORTER_OTLP_PROTOCOL=\"http/json\""),
            "{e}"
        );
    }
}
