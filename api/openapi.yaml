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
    axis at once (429 `busy`, with `Retry-After`), a whole body's time to arrive (408
    `body_timeout`), connections at once (503 `too_many_connections`, once no idle one can
    be closed for it). During shutdown a stream in progress is answered 503 `shutting_down`
    after the records parsed so far are applied.

    Cluster (`flexid serve --nats`): any worker answers for any axis. `GET /v1/axes/{id}`
    and its `estimates`, `history`, `observer`, `drift` and `sensitivity` for an axis
    another worker owns are forwarded to that worker over NATS and its answer returned
    with `X-Flexid-Answered-By: <owner>`; when no owner is known or none answers within
    2 s, the worker answers from its own copy with `X-Flexid-Stale` saying why.
    `parameters` is answered from the owner's last published document (see there); the
    event stream relays the owner's (its events with the owner's ids, polled every
    200 ms, and its parameters once a second; it ends when the asked worker takes the
    axis over); the WebSocket is ingestion and answers 409 `use_the_stream` on a worker.

    Durability: an answer's `snapshot_samples` is committed (synchronously) in the store.
    When the store cannot write (507 `store_full`: disk full, file-size limit; 503
    `store_unavailable`: read-only, locked) nothing of the request is kept and the axis is
    back at its last snapshot: send again from its `samples`. A request on an axis deleted
    meanwhile ends with 410 `axis_deleted`, nothing of it kept.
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
        (samples only: malformed, non_finite, time_not_increasing, period_mismatch,
        time_out_of_range; a batch refused counts all its samples, a stream its bad record),
        `flexid_requests_rejected_total{reason}` (requests and WebSocket frames, one each:
        the same reasons and busy, limit, unauthorized), `flexid_step_seconds{axis}`
        (histogram of the pipeline time per sample [s]), `flexid_queue_depth{axis}`,
        `flexid_observer_swaps_total{axis}`, `flexid_observer_swaps_refused_total{axis}`, `flexid_alarms_total{axis}`,
        `flexid_ekf_resets_total{axis}`, `flexid_axis_samples{axis}`, `flexid_axes`.
      responses:
        "200":
          description: The metrics.
          content:
            text/plain:
              schema: {type: string}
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
              schema: {$ref: "#/components/schemas/Liveness"}
  /v1/axes:
    post:
      summary: Create an axis.
      description: |
        On a worker of a cluster (`flexid serve --nats`) the axis is created cluster-wide:
        its request goes into the cluster's KV bucket `flexid_axes` and every worker
        creates it from there. There the id is also the tail of the subject
        `flexid.samples.<id>` (400 for a leading, trailing or doubled `.`), 409 means the
        cluster has the axis, and 503 `store_unavailable` that the cluster could not be
        written (nothing created).
      requestBody:
        required: true
        content:
          application/json:
            schema: {$ref: "#/components/schemas/CreateAxis"}
      responses:
        "201":
          description: Created.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/AxisSummary"}
        "400": {$ref: "#/components/responses/Error"}
        "403": {$ref: "#/components/responses/Error"}
        "409": {$ref: "#/components/responses/Error"}
        "503": {$ref: "#/components/responses/Error"}
    get:
      summary: List the axes.
      description: |
        On a worker of a cluster, an axis another worker owns is listed with that worker's
        `samples`, `active`, `status` and `health`, from its last document on
        `flexid.params.<axis>` (about once a second); `sensors` and `simulated` are this
        worker's copy's (the owner's document does not carry them), and an axis whose owner
        has not published lately is listed from this worker's own copy, unmarked.
      responses:
        "200":
          description: The axes.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/AxisList"}
  /v1/axes/{id}:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    get:
      summary: One axis.
      responses:
        "200":
          description: The axis.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/AxisSummary"}
        "404": {$ref: "#/components/responses/Error"}
    delete:
      summary: Delete an axis and everything stored about it.
      description: |
        On a worker of a cluster the axis leaves the KV bucket `flexid_axes`, and every
        worker deletes it; 503 `store_unavailable` when the bucket could not be written
        (nothing deleted).
      responses:
        "204": {description: Deleted.}
        "404": {$ref: "#/components/responses/Error"}
        "503": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/samples:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    post:
      summary: Ingest samples.
      description: |
        Bodies are parsed as they stream in. `application/json` (an array) and `text/csv`
        (header `t,u,f,ddy[,y][,tooth_hz]`, columns in any order, `ddy`, `y` and `tooth_hz` optional) are all or
        nothing. `application/x-ndjson` (one record per line) and
        `application/octet-stream` (packed little-endian f64 records, fields named by the
        `X-Flexid-Fields` header, default `t,u,f,ddy`) are streams: they stop at the first
        bad record, and the error says how many were applied. Time must increase by whole
        sample periods; a short gap is bridged by prediction, a long one restarts the
        estimators (both reported). A body whose first 8 steps are all the same multiple
        (2 or more) of the axis's period, or all the same fraction (1/2 or less) of it, was
        recorded at another period and is refused whole as `period_mismatch`, naming both
        periods (a 1 kHz recording posted to a 10 kHz axis, or a 10 kHz one to a 1 kHz
        axis), in every body format; a few long steps among steps of one period are a gap. 422 codes: `non_finite`,
        `time_not_increasing`, `period_mismatch`, `time_out_of_range` (a time too large for
        a double to resolve the period). On a worker of a cluster (`flexid serve --nats`)
        this route, like the WebSocket, is 409 `use_the_stream`: samples go through the
        stream `flexid.samples.<axis>` (NATS or MQTT), where the axis's owner applies each
        message once and a takeover replays them; nothing of the request is applied.
      parameters:
        - name: X-Flexid-Fields
          in: header
          required: false
          schema: {type: string, example: "t,u,f,ddy"}
        - name: X-Flexid-Columns
          in: header
          required: false
          description: |
            For a `text/csv` body: which column gives each field, the syntax of the command
            line's `--columns` (`field=header[unit]*scale`, comma-separated; fields left out
            are read from their own names), e.g. `t=t_s,u=qm_m,f=vir_V*35.15` or
            `u=X_mm[mm]`. A mapping that does not parse, or one sent with another body
            format, is 400 `bad_request`; a mapped column the header lacks is 400
            `bad_request` too.
          schema: {type: string, example: "t=t_s,u=qm_m,f=vir_V*35.15"}
      requestBody:
        required: true
        content:
          application/json:
            schema:
              type: array
              items: {$ref: "#/components/schemas/Sample"}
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
              schema: {$ref: "#/components/schemas/Ingested"}
        "400": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
        "408": {$ref: "#/components/responses/Error"}
        "409": {$ref: "#/components/responses/Error"}
        "413": {$ref: "#/components/responses/Error"}
        "415": {$ref: "#/components/responses/Error"}
        "422": {$ref: "#/components/responses/Error"}
        "429":
          description: The axis's ingestion queue is full; retry after `Retry-After` seconds.
          headers:
            Retry-After:
              schema: {type: integer}
          content:
            application/json:
              schema: {$ref: "#/components/schemas/ErrorBody"}
        "410": {$ref: "#/components/responses/Error"}
        "503": {$ref: "#/components/responses/Error"}
        "507": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/parameters:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    get:
      summary: The identified parameters, the observer's, and the truth of a simulated axis.
      description: |
        On a worker of a cluster, for an axis another worker owns: that worker's last
        document published on `flexid.params.<axis>` (about once a second), with the
        headers `X-Flexid-Answered-By` (the owner) and `X-Flexid-Age-Ms` (how long ago it
        arrived). Without them the answer is this worker's own copy: it owns the axis, or
        has no document of an owner from the last 5 s (then with `X-Flexid-Stale`). A worker
        that has just taken an axis over answers as its owner once it has restored it and
        caught up with its subject.
      responses:
        "200":
          description: Parameters.
          headers:
            X-Flexid-Answered-By:
              description: The worker that owns the axis and published this document (cluster only).
              schema: {type: string}
            X-Flexid-Age-Ms:
              description: Milliseconds since that document arrived (cluster only).
              schema: {type: integer, minimum: 0}
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Parameters"}
        "404": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/estimates:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    get:
      summary: The latest TCP estimate and a decimated recent history.
      description: |
        The history pages with `since` (entries after a time) and `limit` (the newest N):
        a client polling passes the last `t` it saw as `since`.
      parameters:
        - {$ref: "#/components/parameters/Since"}
        - {$ref: "#/components/parameters/Limit"}
      responses:
        "200":
          description: Estimates.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Estimates"}
        "400": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/history:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    get:
      summary: Every identifier's estimate and the simulated truth, once per second of sample time.
      description: |
        What the live page draws from before it opened: a point after each applied chunk
        that ends at least `every_s` of sample time after the last point, the newest 1800
        kept (30 minutes). Pages with `since` (points after a time) and `limit` (the newest
        N); without `limit`, every point kept.
      parameters:
        - {$ref: "#/components/parameters/Since"}
        - {$ref: "#/components/parameters/Limit"}
      responses:
        "200":
          description: The history.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/History"}
        "400": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/observer:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    get:
      summary: "The observer's current matrices (`G, H, C, K_I, Q, R`, row-major), version, poles and swap log."
      responses:
        "200":
          description: The observer.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Observer"}
        "404": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/drift:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    get:
      summary: History, drift rates, axis-change alarms and the resonance-versus-position map.
      description: |
        The history pages with `since` (entries after a time) and `limit` (the newest N):
        a client polling passes the last `t` it saw as `since`.
      parameters:
        - {$ref: "#/components/parameters/Since"}
        - {$ref: "#/components/parameters/Limit"}
      responses:
        "200":
          description: Drift.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Drift"}
        "400": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/sensitivity:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    get:
      summary: The paper's figure 5 over the recent window.
      description: |
        With the TCP reference `y` in the stream, `kind: ratio`: for each parameter (`wn`,
        `xi`, `m1`, `m2`) and error (±5, 10, 20, 30, 50 %), std(TCP error, identified
        parameters) / std(TCP error, parameter scaled). Without it, `kind: shift_m`: how far
        the TCP estimate moves [m] for each parameter error. 409 `not_enough_data` below
        1000 contiguous samples, 409 `not_computable` when the table cannot be computed.
      responses:
        "200":
          description: The table.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Sensitivity"}
        "404": {$ref: "#/components/responses/Error"}
        "409": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/events:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    get:
      summary: Server-Sent Events of the axis.
      description: |
        `event: swap | alarm | gap` (with an `id`; reconnect with `Last-Event-ID` to get
        what was missed, as far as the axis still keeps it) as they happen, their `data`
        an `Event` (`#/components/schemas/Event`); and `event: parameters` once a second,
        its `data` the parameters document (`#/components/schemas/Parameters`).
      responses:
        "200":
          description: The event stream.
          content:
            text/event-stream:
              schema: {type: string}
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
        (the `fields` in order); each is answered with a text frame, a `FrameAnswer`
        (`#/components/schemas/FrameAnswer`: `{accepted, samples, latest, ekf}`). A bad
        frame is answered with the error body `{error, detail, index?, accepted}` and the
        socket closes; records before the bad one stay applied. A frame that finds the
        axis busy is answered 429 `busy` and not applied; the session goes on.
      responses:
        "101": {description: Switching protocols.}
        "400": {$ref: "#/components/responses/Error"}
        "426": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
  /v1/axes/{id}/simulate:
    parameters: [{$ref: "#/components/parameters/AxisId"}]
    post:
      summary: Stream a built-in simulated axis into this axis.
      description: |
        On a worker of a cluster: 409 `use_the_stream` (its samples would skip the stream).
      requestBody:
        required: true
        content:
          application/json:
            schema: {$ref: "#/components/schemas/SimulateRequest"}
      responses:
        "202":
          description: Started.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/SimulationStarted"}
        "400": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
        "409": {$ref: "#/components/responses/Error"}
components:
  securitySchemes:
    bearer:
      type: http
      scheme: bearer
      description: only when the service was started with a token
  parameters:
    AxisId:
      name: id
      in: path
      required: true
      schema: {type: string, pattern: "^[A-Za-z0-9_.-]{1,64}$"}
    Since:
      name: since
      in: query
      required: false
      description: Only history entries with `t > since` [s]; a value that is not a finite number is 400 `bad_request`.
      schema: {type: number}
    Limit:
      name: limit
      in: query
      required: false
      description: |
        The most history entries, the newest kept (newest last); default 1000, at most
        10000. A value that is not a count from 1 to 10000 is 400 `bad_request`.
      schema: {type: integer, minimum: 1, maximum: 10000, default: 1000}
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
      additionalProperties: false
      properties:
        error:
          type: string
          description: a stable code; its HTTP status is fixed per code
          enum: [bad_request, malformed_body, malformed_record, unauthorized, axis_limit,
                 not_found, stream_too_long, idle_timeout, conflict, use_the_stream,
                 not_enough_data,
                 not_computable, body_too_large, too_many_records, unsupported_media_type,
                 non_finite, time_not_increasing, period_mismatch, time_out_of_range,
                 upgrade_required, busy, internal, shutting_down, axis_deleted,
                 body_timeout, store_unavailable, store_full, too_many_connections,
                 method_not_allowed, uri_too_long, headers_too_large]
        detail: {type: string, description: what went wrong, in words}
        index: {type: integer, description: "the offending record of the request (0-based)"}
        accepted: {type: integer, description: records a stream applied before it stopped}
    Liveness:
      type: object
      required: [status]
      additionalProperties: false
      properties:
        status: {type: string, const: ok}
    Sample:
      type: object
      required: [t, u, f]
      additionalProperties: false
      properties:
        t: {type: number, description: "time [s]"}
        u: {type: number, description: "slide position from the linear scale [m]"}
        f: {type: number, description: "motor force [N]"}
        ddy: {type: number, description: "TCP acceleration [m/s²]"}
        y: {type: number, description: "TCP position from a reference encoder [m]"}
        tooth_hz: {type: number, description: "fundamental of a periodic process force [Hz] (spindle speed × teeth); optional in every format, accepted and not yet used by the identifiers"}
    CreateAxis:
      type: object
      required: [id, sample_period_s]
      additionalProperties: false
      properties:
        id: {type: string, pattern: "^[A-Za-z0-9_.-]{1,64}$"}
        sample_period_s: {type: number, exclusiveMinimum: 0, maximum: 1, description: "sample period [s]"}
        initial:
          type: object
          description: "one of fn_hz, wn_rad_s; default 50 Hz, 0.05, 100 kg, 0.5"
          required: [xi, m1_kg, mu]
          additionalProperties: false
          properties:
            fn_hz: {type: number, description: "natural frequency [Hz]"}
            wn_rad_s: {type: number, description: "natural frequency [rad/s]"}
            xi: {type: number, description: "damping ratio [-]"}
            m1_kg: {type: number, description: "slide mass [kg]"}
            mu: {type: number, description: "mass ratio M2/M1 [-]"}
        identifiers:
          type: array
          description: the identifiers to run (default both)
          items: {type: string, enum: [ekf, rls]}
        columns:
          type: string
          description: |
            The column mapping of this axis's `text/csv` bodies, the syntax of the command
            line's `--columns` and of the `X-Flexid-Columns` header (which takes its place
            for one request): e.g. `t=t_s,u=qm_m,f=vir_V*35.15`. One that does not parse is
            400 `bad_request` at creation. Other body formats ignore it.
          example: "t=t_s,u=qm_m,f=vir_V*35.15"
        sensors:
          type: object
          description: what the identifiers should know of the sensors
          additionalProperties: false
          properties:
            acc_bandwidth_hz: {type: number, exclusiveMinimum: 0, description: "the accelerometer's first-order bandwidth [Hz]; the EKF and the RLS pass the scale and the force through the same lag"}
            acc_noise_m_s2: {type: number, exclusiveMinimum: 0, description: "the accelerometer's noise, standard deviation per sample [m/s²]; left out, read off the axis's first second of samples (docs/model.md §1.5)"}
            scale_resolution_m: {type: number, exclusiveMinimum: 0, description: "the linear scale's resolution [m]; left out, read off the first second of samples"}
            force_noise_n: {type: number, minimum: 0, description: "the motor force's noise, standard deviation per sample [N]; left out, read off the first second of samples (an upper bound: docs/model.md §1.5), 1 N until then"}
        drive:
          type: object
          description: what the EKF should know of the drive
          additionalProperties: false
          properties:
            current_loop_time_constant_s: {type: number, exclusiveMinimum: 0, description: "the current loop as a first-order lag [s]: the force's shape between two samples, which the EKF integrates and the RLS filters; leave it out to take the force as linear between samples (at 1 kHz the choice decides the damping)"}
    SimulateRequest:
      type: object
      required: [scenario]
      additionalProperties: false
      properties:
        scenario: {type: string, description: "a built-in scenario (flexid scenarios)"}
        speed: {type: number, default: 1, description: "simulated seconds per real second, in (0, 10000]"}
        duration_s: {type: number, description: "how long to run [simulated s] (default the scenario's duration)"}
        loop: {type: boolean, default: false, description: keep going past the scenario's end}
        seed: {type: integer, description: "noise seed (default the scenario's)"}
    SimulationStarted:
      type: object
      required: [axis, scenario, speed, samples, loop]
      additionalProperties: false
      properties:
        axis: {type: string}
        scenario: {type: string}
        speed: {type: number, description: "simulated seconds per real second"}
        samples: {type: [integer, "null"], description: "samples it will stream (null: until stopped)"}
        loop: {type: boolean}
    Ingested:
      type: object
      required: [accepted, samples, snapshot_samples, gaps_bridged, restarts, swaps]
      additionalProperties: false
      properties:
        accepted: {type: integer, description: records applied by this request}
        samples: {type: integer, description: records applied to the axis so far}
        snapshot_samples: {type: integer, description: "samples of the axis's last committed snapshot: what survives a crash"}
        gaps_bridged: {type: integer, description: gaps bridged by prediction}
        restarts: {type: integer, description: restarts of the estimators after a long gap}
        swaps: {type: integer, description: observer swaps during this request}
    AxisList:
      type: object
      required: [axes]
      additionalProperties: false
      properties:
        axes:
          type: array
          description: every axis, in id order
          items: {$ref: "#/components/schemas/AxisSummary"}
    AxisSummary:
      type: object
      required: [id, sample_period_s, samples, active, status, identifiers, simulated, health, sensors]
      additionalProperties: false
      properties:
        id: {type: string}
        sample_period_s: {type: number, description: "sample period [s]"}
        samples: {type: integer, description: samples applied so far}
        active: {type: [string, "null"], enum: [ekf, rls, null], description: the identifier the observer follows}
        status: {type: [string, "null"], enum: [converging, converged, insufficient_excitation, diverged, disturbed, null]}
        identifiers: {type: array, items: {type: string, enum: [ekf, rls]}}
        simulated: {type: boolean, description: whether a simulation streams or streamed into it}
        health: {$ref: "#/components/schemas/Health"}
        sensors: {$ref: "#/components/schemas/SensorFigures"}
    SensorFigures:
      type: object
      description: |
        The sensor figures the identifiers use, each with its source: `stated` (with the
        axis), `read` (off the first second of samples its identifiers saw, after which
        they start again on those samples with them, and before which nothing is retuned;
        docs/model.md §1.5) or `default` (not stated, and not read: not yet, or nothing to
        read off the samples). A restarted process reads
        them again.
      required: [acc_noise_m_s2, acc_noise_source, scale_resolution_m, scale_resolution_source, force_noise_n, force_noise_source, acc_bandwidth_hz]
      additionalProperties: false
      properties:
        acc_noise_m_s2: {type: number, description: "[m/s²]"}
        acc_noise_source: {type: string, enum: [stated, read, default]}
        scale_resolution_m: {type: number, description: "[m]"}
        scale_resolution_source: {type: string, enum: [stated, read, default]}
        force_noise_n: {type: number, description: "[N]"}
        force_noise_source: {type: string, enum: [stated, read, default]}
        acc_bandwidth_hz: {type: [number, "null"], description: "[Hz], if given"}
    Health:
      type: array
      description: |
        What looks wrong with the axis's data now (empty: nothing; not latched). `issue` is
        `stuck` (`channel` f or ddy repeated bit for bit since `since_t` [s], `samples`
        readings), `observer_restarted` (`t` [s]: extreme input overflowed the observer),
        `accelerometer_sign_flipped` (`correlation` with the scale's acceleration below
        2 Hz), `accelerometer_gain` (`gain` against the scale), `accelerometer_unrelated`
        (`correlation`), `accelerometer` (undecided), `tcp_force` (`since_t` [s]: a force
        acts on the TCP, a cut or an impact; the EKF learns from the slide's equation alone,
        says `disturbed`, and nothing is retuned meanwhile), `second_mode` (`hz`: a second
        structural mode above the first; the identifiers learn the first mode's equivalent
        two-mass axis from the signals below it); `detail` says it in words.
      items: {$ref: "#/components/schemas/HealthEntry"}
    HealthEntry:
      oneOf:
        - type: object
          required: [issue, channel, since_t, samples, detail]
          additionalProperties: false
          properties:
            issue: {const: stuck}
            channel: {type: string, enum: [f, ddy]}
            since_t: {type: number, description: "time of the first repeated reading [s]"}
            samples: {type: integer, description: readings so far}
            detail: {type: string}
        - type: object
          required: [issue, t, detail]
          additionalProperties: false
          properties:
            issue: {const: observer_restarted}
            t: {type: number, description: "when [s]"}
            detail: {type: string}
        - type: object
          required: [issue, since_t, detail]
          additionalProperties: false
          properties:
            issue: {const: tcp_force}
            since_t: {type: number, description: "when the EKF first saw the force on the TCP [s]"}
            detail: {type: string}
        - type: object
          required: [issue, hz, detail]
          additionalProperties: false
          properties:
            issue: {const: second_mode}
            hz: {type: number, description: "the second mode's frequency [Hz]"}
            detail: {type: string}
        - type: object
          required: [issue, correlation, detail]
          additionalProperties: false
          properties:
            issue: {type: string, enum: [accelerometer_sign_flipped, accelerometer_unrelated]}
            correlation: {type: number, description: "correlation with the scale's acceleration below 2 Hz [-]"}
            detail: {type: string}
        - type: object
          required: [issue, gain, detail]
          additionalProperties: false
          properties:
            issue: {const: accelerometer_gain}
            gain: {type: number, description: "gain against the scale's acceleration [-]"}
            detail: {type: string}
        - type: object
          required: [issue, detail]
          additionalProperties: false
          properties:
            issue: {const: accelerometer}
            detail: {type: string}
    Params:
      type: object
      required: [wn_rad_s, fn_hz, xi, m1_kg, mu]
      additionalProperties: false
      properties:
        wn_rad_s: {type: number, description: "natural frequency [rad/s]"}
        fn_hz: {type: number, description: "natural frequency [Hz]"}
        xi: {type: number, description: "damping ratio [-]"}
        m1_kg: {type: number, description: "slide mass [kg]"}
        mu: {type: number, description: "mass ratio M2/M1 [-]"}
    Std:
      type: object
      description: standard deviations, in the parameters' units
      required: [wn_rad_s, xi, m1_kg, mu]
      additionalProperties: false
      properties:
        wn_rad_s: {type: number, description: "[rad/s]"}
        xi: {type: number, description: "[-]"}
        m1_kg: {type: number, description: "[kg]"}
        mu: {type: number, description: "[-]"}
    Estimate:
      type: object
      required: [status, wn_rad_s, fn_hz, xi, m1_kg, mu, m2_kg, std, figures]
      additionalProperties: false
      properties:
        status:
          type: string
          enum: [converging, converged, insufficient_excitation, diverged, disturbed]
          description: >-
            converging: still learning; converged: every standard deviation under its
            threshold; insufficient_excitation: the data carry too little information, the
            estimate is held; diverged: the innovations were inconsistent, the estimator
            was reset to its last good estimate; disturbed: the data hold a force or a
            dynamic the model does not explain (a cutting force, an impact), the estimate
            is held at its last consistent value. Only converging and converged estimates
            are acted on (observer swaps, drift alarms).
        wn_rad_s: {type: number, description: "natural frequency [rad/s]"}
        fn_hz: {type: number, description: "natural frequency [Hz]"}
        xi: {type: number, description: "damping ratio [-]"}
        m1_kg: {type: number, description: "slide mass [kg]"}
        mu: {type: number, description: "mass ratio M2/M1 [-]"}
        m2_kg: {type: number, description: "headstock mass mu M1 [kg]"}
        std: {$ref: "#/components/schemas/Std"}
        figures:
          type: object
          description: the figures behind the status
          required: [nis, excitation, excitation_threshold, resets, tcp_force, second_mode_hz, tracking_std]
          additionalProperties: false
          properties:
            nis: {type: number, description: "mean normalised innovation squared (1 when consistent) [-]"}
            excitation: {type: number, description: "excitation measure (identifier-specific)"}
            excitation_threshold: {type: number, description: the excitation below which it is insufficient}
            resets: {type: integer, description: resets after a divergence}
            tcp_force: {type: boolean, description: "a force on the TCP (a cut, an impact) keeps the accelerometer out of the update; the EKF learns on from the slide's equation (M1, stiffness and damping over M1); status disturbed"}
            second_mode_hz: {type: [number, "null"], description: "a second structural mode above the first [Hz], null while none is named; named, the identifier learns from the signals below it (the first mode's equivalent two-mass axis)"}
            tracking_std:
              allOf: [{$ref: "#/components/schemas/Std"}]
              description: >-
                the part of std that allows for a parameter that moves (the identifier's
                lag behind it, from the slide's travel or the estimate's trend), in the
                parameters' units; sqrt(std² - tracking_std²) is the estimation part, the
                error if the axis holds still. Zero for the modal fit; all of std where the RLS's
                floor for a travelled slide or its two memories' difference sets it.
    Parameters:
      type: object
      required: [axis, samples, t, active, ekf, rls, observer, truth, u_m, health]
      additionalProperties: false
      properties:
        axis: {type: string}
        samples: {type: integer, description: every sample applied so far}
        t: {type: [number, "null"], description: "time of the last sample [s]"}
        active: {type: [string, "null"], enum: [ekf, rls, null], description: the identifier the observer follows}
        ekf:
          oneOf:
            - {$ref: "#/components/schemas/Estimate"}
            - {type: "null"}
        rls:
          oneOf:
            - {$ref: "#/components/schemas/Estimate"}
            - {type: "null"}
        observer:
          type: object
          description: the parameters the observer's matrices were built from
          required: [wn_rad_s, fn_hz, xi, m1_kg, mu, version, swaps, refused]
          additionalProperties: false
          properties:
            wn_rad_s: {type: number, description: "natural frequency [rad/s]"}
            fn_hz: {type: number, description: "natural frequency [Hz]"}
            xi: {type: number, description: "damping ratio [-]"}
            m1_kg: {type: number, description: "slide mass [kg]"}
            mu: {type: number, description: "mass ratio M2/M1 [-]"}
            version: {type: integer, description: the matrices' version}
            swaps: {type: integer, description: swaps so far}
            refused:
              type: object
              description: >-
                swaps wanted but refused: a candidate goes in only when its estimate is
                trusted (converging or converged, not disturbed, the identifiers agreeing,
                for 0.5 s) and it predicts the last 0.1 s of samples no worse than the
                running set
              required: [total, untrusted, design_failed, worse_in_shadow]
              additionalProperties: false
              properties:
                total: {type: integer}
                untrusted: {type: integer}
                design_failed: {type: integer}
                worse_in_shadow: {type: integer}
        truth:
          description: "simulated axes only: the truth at the last sample"
          oneOf:
            - type: object
              required: [wn_rad_s, fn_hz, xi, m1_kg, mu, t]
              additionalProperties: false
              properties:
                wn_rad_s: {type: number, description: "natural frequency [rad/s]"}
                fn_hz: {type: number, description: "natural frequency [Hz]"}
                xi: {type: number, description: "damping ratio [-]"}
                m1_kg: {type: number, description: "slide mass [kg]"}
                mu: {type: number, description: "mass ratio M2/M1 [-]"}
                t: {type: number, description: "time [s]"}
            - {type: "null"}
        u_m: {type: [number, "null"], description: "the last slide position [m]"}
        health: {$ref: "#/components/schemas/Health"}
    Tcp:
      type: object
      description: the observer's TCP estimate at one sample
      required: [t, y_m, dy_m_s, ddy_m_s2, ddy_spring_m_s2, u_m, du_m_s, version]
      additionalProperties: false
      properties:
        t: {type: number, description: "time [s]"}
        y_m: {type: number, description: "TCP position [m]"}
        dy_m_s: {type: number, description: "TCP velocity [m/s]"}
        ddy_m_s2: {type: number, description: "TCP acceleration with the external force [m/s²]"}
        ddy_spring_m_s2: {type: number, description: "TCP acceleration from the spring alone, the second row of C x̂ [m/s²]"}
        u_m: {type: number, description: "slide position [m]"}
        du_m_s: {type: number, description: "slide velocity [m/s]"}
        version: {type: integer, description: version of the matrices that produced it}
    Estimates:
      type: object
      required: [axis, latest, history]
      additionalProperties: false
      properties:
        axis: {type: string}
        latest:
          oneOf:
            - {$ref: "#/components/schemas/Tcp"}
            - {type: "null"}
        history:
          type: array
          description: the decimated recent history with `t > since`, the newest `limit` entries, oldest first
          items:
            type: object
            required: [t, y_m, dy_m_s, ddy_m_s2, ddy_spring_m_s2, u_m, du_m_s, version, u_measured_m, y_reference_m]
            additionalProperties: false
            properties:
              t: {type: number, description: "time [s]"}
              y_m: {type: number, description: "TCP position [m]"}
              dy_m_s: {type: number, description: "TCP velocity [m/s]"}
              ddy_m_s2: {type: number, description: "TCP acceleration with the external force [m/s²]"}
              ddy_spring_m_s2: {type: number, description: "TCP acceleration from the spring alone [m/s²]"}
              u_m: {type: number, description: "slide position, estimated [m]"}
              du_m_s: {type: number, description: "slide velocity [m/s]"}
              version: {type: integer}
              u_measured_m: {type: number, description: "the scale's reading [m]"}
              y_reference_m: {type: [number, "null"], description: "the TCP reference, when the stream carries it [m]"}
    History:
      type: object
      required: [axis, every_s, points]
      additionalProperties: false
      properties:
        axis: {type: string}
        every_s: {type: number, description: "least sample time between two points [s]"}
        points:
          type: array
          description: the points with `t > since`, the newest `limit`, oldest first
          items:
            type: object
            required: [t, u_m, ekf, rls, truth]
            additionalProperties: false
            properties:
              t: {type: number, description: "time of the last sample [s]"}
              u_m: {type: number, description: "slide position there [m]"}
              ekf:
                description: the EKF's estimate, null where it does not run
                oneOf:
                  - {$ref: "#/components/schemas/HistoryEstimate"}
                  - {type: "null"}
              rls:
                description: the RLS's estimate, null where it does not run
                oneOf:
                  - {$ref: "#/components/schemas/HistoryEstimate"}
                  - {type: "null"}
              truth:
                description: "simulated axes only: the simulator's truth (never a measurement)"
                oneOf:
                  - {$ref: "#/components/schemas/Params"}
                  - {type: "null"}
    HistoryEstimate:
      type: object
      description: an identifier's estimate as the page draws it (the fields of Estimate under the same names)
      required: [status, wn_rad_s, fn_hz, xi, m1_kg, mu, std]
      additionalProperties: false
      properties:
        status:
          type: string
          enum: [converging, converged, insufficient_excitation, diverged, disturbed]
          description: as in Estimate
        wn_rad_s: {type: number, description: "natural frequency [rad/s]"}
        fn_hz: {type: number, description: "natural frequency [Hz]"}
        xi: {type: number, description: "damping ratio [-]"}
        m1_kg: {type: number, description: "slide mass [kg]"}
        mu: {type: number, description: "mass ratio M2/M1 [-]"}
        std: {$ref: "#/components/schemas/Std"}
    FrameAnswer:
      type: object
      description: the answer to a WebSocket frame
      required: [accepted, samples, latest, ekf]
      additionalProperties: false
      properties:
        accepted: {type: integer, description: records of this frame applied}
        samples: {type: integer, description: records applied to the axis so far}
        latest:
          oneOf:
            - {$ref: "#/components/schemas/Tcp"}
            - {type: "null"}
        ekf:
          oneOf:
            - {$ref: "#/components/schemas/Estimate"}
            - {type: "null"}
    Matrix:
      type: array
      description: row-major
      items: {type: array, items: {type: number}}
    Swap:
      type: object
      required: [t, version, parameters]
      additionalProperties: false
      properties:
        t: {type: number, description: "when the estimate that asked for it was made [s]"}
        version: {type: integer, description: the version published}
        parameters: {$ref: "#/components/schemas/Params"}
    Observer:
      type: object
      required: [axis, version, swaps, sample_period_s, parameters, G, H, C, K_I, Q, R, poles, swap_log]
      additionalProperties: false
      properties:
        axis: {type: string}
        version: {type: integer, description: the matrices' version}
        swaps: {type: integer, description: swaps so far}
        sample_period_s: {type: number, description: "sample period [s]"}
        parameters: {$ref: "#/components/schemas/Params"}
        G: {$ref: "#/components/schemas/Matrix"}
        H: {$ref: "#/components/schemas/Matrix"}
        C: {$ref: "#/components/schemas/Matrix"}
        K_I: {$ref: "#/components/schemas/Matrix"}
        Q: {$ref: "#/components/schemas/Matrix"}
        R: {$ref: "#/components/schemas/Matrix"}
        poles:
          type: array
          description: "eigenvalues of G - K_I C (z-plane)"
          items:
            type: object
            required: [re, im, abs]
            additionalProperties: false
            properties:
              re: {type: number}
              im: {type: number}
              abs: {type: number, description: modulus}
        swap_log:
          type: array
          description: the latest swaps (at most 200), newest first
          items: {$ref: "#/components/schemas/Swap"}
    Event:
      description: "an event of the axis: the `data` of an SSE event, an entry of the drift document's `events`"
      oneOf:
        - type: object
          required: [kind, t, version, parameters]
          additionalProperties: false
          properties:
            kind: {const: swap}
            t: {type: number, description: "when the estimate that asked for it was made [s]"}
            version: {type: integer}
            parameters: {$ref: "#/components/schemas/Params"}
        - type: object
          required: [kind, t, parameter, z]
          additionalProperties: false
          properties:
            kind: {const: alarm}
            t: {type: number, description: "when [s]"}
            parameter: {type: string, enum: [wn, mu]}
            z: {type: number, description: "the change statistic [-]"}
        - type: object
          required: [kind, t, missing, restarted]
          additionalProperties: false
          properties:
            kind: {const: gap}
            t: {type: number, description: "time of the sample after the gap [s]"}
            missing: {type: integer, description: missing samples}
            restarted: {type: boolean, description: whether the estimators restarted}
    Drift:
      type: object
      required: [axis, rates, alarms, map, history, events]
      additionalProperties: false
      properties:
        axis: {type: string}
        rates:
          type: object
          description: relative drift rates over the recent window
          required: [wn_per_s, xi_per_s, mu_per_s]
          additionalProperties: false
          properties:
            wn_per_s: {type: number, description: "d ln wn / dt [1/s]"}
            xi_per_s: {type: number, description: "d ln xi / dt [1/s]"}
            mu_per_s: {type: number, description: "d ln mu / dt [1/s]"}
        alarms:
          type: array
          items:
            type: object
            required: [t, kind, parameter, position_m, expected, observed, z]
            additionalProperties: false
            properties:
              t: {type: number, description: "when [s]"}
              kind: {const: axis_change}
              parameter: {type: string, enum: [wn, mu]}
              position_m: {type: number, description: "slide position [m]"}
              expected: {type: number, description: "the reference value (the parameter's unit)"}
              observed: {type: number, description: "the recent value (the parameter's unit)"}
              z: {type: number, description: "the change statistic [-]"}
        map:
          type: array
          description: the resonance-versus-position map, by bin
          items:
            type: object
            required: [position_m, count, wn_rad_s, fn_hz, wn_std_rad_s, xi, xi_std]
            additionalProperties: false
            properties:
              position_m: {type: number, description: "centre of the bin [m]"}
              count: {type: integer, description: estimates taken there}
              wn_rad_s: {type: number, description: "mean natural frequency [rad/s]"}
              fn_hz: {type: number, description: "mean natural frequency [Hz]"}
              wn_std_rad_s: {type: number, description: "its standard deviation [rad/s]"}
              xi: {type: number, description: "mean damping ratio [-]"}
              xi_std: {type: number, description: "its standard deviation [-]"}
        history:
          type: array
          description: every 10th point of the history (the newest always) with `t > since`, the newest `limit` of them, oldest first
          items:
            type: object
            required: [t, position_m, status, wn_rad_s, fn_hz, xi, m1_kg, mu, std]
            additionalProperties: false
            properties:
              t: {type: number, description: "time [s]"}
              position_m: {type: number, description: "slide position [m]"}
              status: {type: string, enum: [converging, converged, insufficient_excitation, diverged, disturbed]}
              wn_rad_s: {type: number, description: "natural frequency [rad/s]"}
              fn_hz: {type: number, description: "natural frequency [Hz]"}
              xi: {type: number, description: "damping ratio [-]"}
              m1_kg: {type: number, description: "slide mass [kg]"}
              mu: {type: number, description: "mass ratio M2/M1 [-]"}
              std: {$ref: "#/components/schemas/Std"}
        events:
          type: array
          description: the latest events (at most 100), newest first
          items: {$ref: "#/components/schemas/Event"}
    Sensitivity:
      type: object
      required: [axis, kind, description, samples, errors, baseline_error_m, parameters, rows]
      additionalProperties: false
      properties:
        axis: {type: string}
        kind: {type: string, enum: [ratio, shift_m], description: "ratio with the TCP reference in the stream; shift_m [m] without"}
        description: {type: string, description: what the values are}
        samples: {type: integer, description: samples used}
        errors: {type: array, items: {type: number}, description: "the relative parameter errors of the columns [-]"}
        baseline_error_m: {type: [number, "null"], description: "std(ŷ - y) with the identified parameters [m], with the TCP reference"}
        parameters: {$ref: "#/components/schemas/Params"}
        rows:
          type: array
          items:
            type: object
            required: [parameter, values]
            additionalProperties: false
            properties:
              parameter: {type: string, enum: [wn, xi, m1, m2]}
              values:
                type: array
                description: "one per error: the ratio [-] or the shift [m]; null where it cannot be computed"
                items: {type: [number, "null"]}
