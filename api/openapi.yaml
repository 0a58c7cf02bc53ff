openapi: 3.1.0
info:
  title: flexid
  version: 0.1.0
  summary: Online identification of flexible feed axes and a TCP observer kept tuned to them.
  description: |
    Every value is in SI units; field names carry the unit where it is not obvious
    (`wn_rad_s`, `fn_hz`, `m1_kg`, `sample_period_s`). Every error is a JSON body
    `{error, detail, index?, accepted?}`: `error` is a stable code, `detail` a sentence,
    `index` the offending record of a batch, `accepted` how many records a stream applied
    before it stopped.

    Security: the service listens on loopback unless started with a token (`--token` or
    `FLEXID_TOKEN`); with a token every route but `/healthz` (and the live page's static
    files at `/` and `/assets/`, outside this API) needs `Authorization: Bearer <token>`
    (401 `unauthorized` otherwise).

    Limits (each a flag of `flexid serve`): body size (413 `body_too_large`), records per
    request (413 `too_many_records`), axes (403 `axis_limit`), length of a streamed request
    (408 `stream_too_long`), a stalled body (408 `idle_timeout`), ingestion requests per
    axis at once (429 `busy`, with `Retry-After`). During shutdown a stream in progress is
    answered 503 `shutting_down` after the records parsed so far are applied.
servers:
  - url: http://127.0.0.1:8080
security:
  - bearer: []
paths:
  /metrics:
    get:
      summary: Counters in the Prometheus text format.
      description: |
        `flexid_samples_accepted_total{axis}`, `flexid_samples_rejected_total{reason}`
        (malformed, non_finite, time_not_increasing, period_mismatch; and busy, limit,
        unauthorized, which count requests), `flexid_step_seconds{axis}` (histogram of the
        pipeline time per sample), `flexid_queue_depth{axis}`,
        `flexid_observer_swaps_total{axis}`, `flexid_alarms_total{axis}`,
        `flexid_ekf_resets_total{axis}`, `flexid_axis_samples{axis}`, `flexid_axes`.
      responses:
        "200":
          description: The metrics.
          content:
            text/plain: {schema: {type: string}}
        "401": {$ref: "#/components/responses/Error"}
  /healthz:
    get:
      summary: Liveness (open without the token).
      security: []
      responses:
        "200":
          description: The service runs.
          content:
            application/json:
              schema: {type: object, properties: {status: {type: string, const: ok}}}
  /v1/axes:
    post:
      summary: Create an axis.
      requestBody:
        required: true
        content:
          application/json:
            schema: {$ref: "#/components/schemas/CreateAxis"}
      responses:
        "201": {description: Created., content: {application/json: {schema: {$ref: "#/components/schemas/AxisSummary"}}}}
        "400": {$ref: "#/components/responses/Error"}
        "403": {$ref: "#/components/responses/Error"}
        "409": {$ref: "#/components/responses/Error"}
    get:
      summary: List the axes.
      responses:
        "200":
          description: The axes.
          content:
            application/json:
              schema: {type: object, properties: {axes: {type: array, items: {$ref: "#/components/schemas/AxisSummary"}}}}
  /v1/axes/{id}:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    get:
      summary: One axis.
      responses:
        "200": {description: The axis., content: {application/json: {schema: {$ref: "#/components/schemas/AxisSummary"}}}}
        "404": {$ref: "#/components/responses/Error"}
    delete:
      summary: Delete an axis and everything stored about it.
      responses:
        "204": {description: Deleted.}
        "404": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/samples:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    post:
      summary: Ingest samples.
      description: |
        Bodies are parsed as they stream in. `application/json` (an array) and `text/csv`
        (header `t,u,f,ddy[,y]`, columns in any order, `ddy` and `y` optional) are all or
        nothing. `application/x-ndjson` (one record per line) and
        `application/octet-stream` (packed little-endian f64 records, fields named by the
        `X-Flexid-Fields` header, default `t,u,f,ddy`) are streams: they stop at the first
        bad record, and the error says how many were applied. Time must increase by whole
        sample periods; a short gap is bridged by prediction, a long one restarts the
        estimators (both reported). 422 codes: `non_finite`, `time_not_increasing`,
        `period_mismatch`, `time_out_of_range` (a time too large for a double to resolve
        the period).
      parameters:
        - name: X-Flexid-Fields
          in: header
          required: false
          schema: {type: string, example: "t,u,f,ddy"}
      requestBody:
        required: true
        content:
          application/json:
            schema: {type: array, items: {$ref: "#/components/schemas/Sample"}}
          application/x-ndjson:
            schema: {type: string}
          text/csv:
            schema: {type: string}
          application/octet-stream:
            schema: {type: string, format: binary}
      responses:
        "200":
          description: Applied.
          content:
            application/json:
              schema:
                type: object
                properties:
                  accepted: {type: integer, description: records applied by this request}
                  samples: {type: integer, description: records applied to the axis so far}
                  snapshot_samples: {type: integer, description: "samples of the axis's last committed snapshot: what survives a crash"}
                  gaps_bridged: {type: integer}
                  restarts: {type: integer}
                  swaps: {type: integer, description: observer swaps during this request}
        "400": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
        "408": {$ref: "#/components/responses/Error"}
        "413": {$ref: "#/components/responses/Error"}
        "415": {$ref: "#/components/responses/Error"}
        "422": {$ref: "#/components/responses/Error"}
        "429":
          description: The axis's ingestion queue is full; retry after `Retry-After` seconds.
          headers:
            Retry-After: {schema: {type: integer}}
          content:
            application/json: {schema: {$ref: "#/components/schemas/ErrorBody"}}
        "503": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/parameters:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    get:
      summary: The identified parameters, the observer's, and the truth of a simulated axis.
      responses:
        "200":
          description: Parameters.
          content:
            application/json:
              schema:
                type: object
                required: [axis, samples, active, observer]
                properties:
                  axis: {type: string}
                  samples: {type: integer, description: every sample applied so far}
                  t: {type: [number, "null"], description: time of the last sample [s]}
                  active: {type: [string, "null"], enum: [ekf, rls, null]}
                  ekf: {oneOf: [{$ref: "#/components/schemas/Estimate"}, {type: "null"}]}
                  rls: {oneOf: [{$ref: "#/components/schemas/Estimate"}, {type: "null"}]}
                  observer:
                    type: object
                    properties:
                      version: {type: integer}
                      swaps: {type: integer}
                      wn_rad_s: {type: number}
                      fn_hz: {type: number}
                      xi: {type: number}
                      m1_kg: {type: number}
                      mu: {type: number}
                  truth: {type: [object, "null"], description: simulated axes only}
        "404": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/estimates:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    get:
      summary: The latest TCP estimate and a decimated recent history.
      responses:
        "200":
          description: Estimates (`y_m`, `dy_m_s`, `ddy_m_s2` (TCP acceleration with the external force), `ddy_spring_m_s2` (the second row of `C x̂` alone), `u_m`, `du_m_s`, `version`).
          content: {application/json: {schema: {type: object}}}
        "404": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/observer:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    get:
      summary: The observer's current matrices (`G, H, C, K_I, Q, R`, row-major), version, poles and swap log.
      responses:
        "200": {description: The observer., content: {application/json: {schema: {type: object}}}}
        "404": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/drift:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    get:
      summary: History, drift rates, axis-change alarms and the resonance-versus-position map.
      responses:
        "200": {description: Drift., content: {application/json: {schema: {type: object}}}}
        "404": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/sensitivity:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    get:
      summary: The paper's figure 5 over the recent window.
      description: |
        With the TCP reference `y` in the stream, `kind: ratio`: for each parameter (`wn`,
        `xi`, `m1`, `m2`) and error (±5, 10, 20, 30, 50 %), std(TCP error, identified
        parameters) / std(TCP error, parameter scaled). Without it, `kind: shift_m`: how far
        the TCP estimate moves [m] for each parameter error.
      responses:
        "200": {description: The table., content: {application/json: {schema: {type: object}}}}
        "404": {$ref: "#/components/responses/Error"}
        "409": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/events:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    get:
      summary: Server-Sent Events of the axis.
      description: |
        `event: swap | alarm | gap` (with an `id`; reconnect with `Last-Event-ID` to get
        what was missed, as far as the axis still keeps it) as they happen, and
        `event: parameters` (the parameters document) once a second.
      responses:
        "200": {description: The event stream., content: {text/event-stream: {schema: {type: string}}}}
        "404": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/ws:
    parameters:
      - {$ref: "#/components/parameters/AxisId"}
      - name: fields
        in: query
        required: false
        schema: {type: string, default: "t,u,f,ddy"}
    get:
      summary: WebSocket ingestion.
      description: |
        Upgrade to a WebSocket. Each binary frame holds packed little-endian f64 records
        (the `fields` in order); each is answered with a text frame
        `{accepted, samples, latest, ekf}`. A bad frame is answered with the error body
        `{error, detail, index?, accepted}` and the socket closes; records before the bad
        one stay applied.
      responses:
        "101": {description: Switching protocols.}
        "400": {$ref: "#/components/responses/Error"}
        "426": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/simulate:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    post:
      summary: Stream a built-in simulated axis into this axis.
      requestBody:
        required: true
        content:
          application/json:
            schema:
              type: object
              required: [scenario]
              properties:
                scenario: {type: string, description: "a built-in scenario (flexid scenarios)"}
                speed: {type: number, default: 1, description: simulated seconds per real second}
                duration_s: {type: number}
                loop: {type: boolean, default: false}
                seed: {type: integer}
      responses:
        "202": {description: Started., content: {application/json: {schema: {type: object}}}}
        "400": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
components:
  securitySchemes:
    bearer: {type: http, scheme: bearer, description: "only when the service was started with a token"}
  parameters:
    AxisId:
      name: id
      in: path
      required: true
      schema: {type: string, pattern: "^[A-Za-z0-9_.-]{1,64}$"}
  responses:
    Error:
      description: An error.
      content:
        application/json:
          schema: {$ref: "#/components/schemas/ErrorBody"}
  schemas:
    ErrorBody:
      type: object
      required: [error, detail]
      properties:
        error: {type: string}
        detail: {type: string}
        index: {type: integer}
        accepted: {type: integer}
    Sample:
      type: object
      required: [t, u, f]
      additionalProperties: false
      properties:
        t: {type: number, description: time [s]}
        u: {type: number, description: slide position from the linear scale [m]}
        f: {type: number, description: motor force [N]}
        ddy: {type: number, description: TCP acceleration [m/s²]}
        y: {type: number, description: TCP position from a reference encoder [m]}
    CreateAxis:
      type: object
      required: [id, sample_period_s]
      additionalProperties: false
      properties:
        id: {type: string, pattern: "^[A-Za-z0-9_.-]{1,64}$"}
        sample_period_s: {type: number, exclusiveMinimum: 0, maximum: 1}
        initial:
          type: object
          description: one of fn_hz, wn_rad_s; default 50 Hz, 0.05, 100 kg, 0.5
          required: [xi, m1_kg, mu]
          properties:
            fn_hz: {type: number}
            wn_rad_s: {type: number}
            xi: {type: number}
            m1_kg: {type: number}
            mu: {type: number}
        identifiers:
          type: array
          items: {type: string, enum: [ekf, rls]}
    AxisSummary:
      type: object
      properties:
        id: {type: string}
        sample_period_s: {type: number}
        samples: {type: integer}
        active: {type: [string, "null"]}
        status: {type: [string, "null"], enum: [converging, converged, insufficient_excitation, diverged, null]}
        identifiers: {type: array, items: {type: string}}
        simulated: {type: boolean}
        health: {$ref: "#/components/schemas/Health"}
    Health:
      type: array
      description: |
        What looks wrong with the axis's data now (empty: nothing; not latched). `issue` is
        `stuck` (`channel` f or ddy repeated bit for bit, `since_t`, `samples`),
        `observer_restarted` (`t`: extreme input overflowed the observer),
        `accelerometer_sign_flipped` (`correlation` with the scale's acceleration below
        2 Hz), `accelerometer_gain` (`gain`), `accelerometer_unrelated` (`correlation`);
        `detail` says it in words.
      items:
        type: object
        required: [issue, detail]
        properties:
          issue: {type: string}
          detail: {type: string}
    Estimate:
      type: object
      properties:
        status: {type: string, enum: [converging, converged, insufficient_excitation, diverged]}
        wn_rad_s: {type: number}
        fn_hz: {type: number}
        xi: {type: number}
        m1_kg: {type: number}
        mu: {type: number}
        m2_kg: {type: number}
        std:
          type: object
          properties:
            wn_rad_s: {type: number}
            xi: {type: number}
            m1_kg: {type: number}
            mu: {type: number}
        figures: {type: object}
