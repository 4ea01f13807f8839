openapi: 3.1.0
info:
  title: reloc serve
  version: "1"
  description: |
    Camera relocalisation as a service: `reloc serve --map [NAME=]DIR` loads each map (a
    dataset whose training split is the map: its images, retrieval index, model if any,
    refinement features and depth) once, and answers queries: an image and its intrinsics in,
    the camera's pose in the map's world out.

    Conventions: `world_from_cam` maps camera coordinates to world coordinates (metres);
    `cam_from_world` is its inverse as COLMAP and hloc write it (`qvec` = qw, qx, qy, qz).
    The camera looks along +z, x right, y down (OpenCV). Intrinsics `fx, fy, cx, cy` are in
    pixels of the image sent, with the centre of the top-left pixel at (0, 0) (OpenCV's and
    reloc's convention); a COLMAP camera line uses COLMAP's (0.5, 0.5) and is converted.

    Every refusal is a JSON `Error` naming the field at fault. With `--token-file`, every
    request needs `Authorization: Bearer <token>`. The tests
    (`crates/reloc-serve/tests/serve.rs`) check the server against this description.
servers:
  - url: http://127.0.0.1:8080
security:
  - {}
  - bearer: []
paths:
  /health:
    get:
      summary: Whether the server is up, and its load.
      responses:
        "200":
          description: Up.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Health" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "405": { $ref: "#/components/responses/MethodNotAllowed" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /metrics:
    get:
      summary: Counters and gauges in the Prometheus text format.
      description: |
        `reloc_requests_total{route,status}`, `reloc_request_duration_seconds` (histogram, by
        route), `reloc_answers_total{map,status}`, `reloc_queue_depth`, `reloc_workers_busy`,
        `reloc_workers`, `reloc_maps`, `reloc_abandoned_total`, `process_uptime_seconds`,
        `process_resident_memory_bytes`.
      responses:
        "200":
          description: The exposition text (version 0.0.4).
          content:
            text/plain:
              schema: { type: string }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "405": { $ref: "#/components/responses/MethodNotAllowed" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/maps:
    get:
      summary: The maps this server holds.
      responses:
        "200":
          description: The maps.
          content:
            application/json:
              schema:
                type: object
                required: [maps]
                properties:
                  maps:
                    type: array
                    items: { $ref: "#/components/schemas/Map" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "405": { $ref: "#/components/responses/MethodNotAllowed" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/maps/{name}/localize:
    post:
      summary: Localise one image against the map `name`.
      description: |
        The image is JPEG or PNG, either as the whole body (`Content-Type: image/jpeg`,
        `image/png`, `application/octet-stream` or none; the format is read from the bytes)
        with the intrinsics as query parameters (each at most once), or as `multipart/form-data`
        with an `image` part and an `intrinsics` part (JSON: `fx, fy, cx, cy` or `camera`,
        and an optional `name`). Its size is read from its header before any pixel is
        decoded: over `--max-image-pixels` it is refused (413), and under 16 pixels a side
        or more than 10 times as long as it is high, or the reverse (400). A query that cannot be localised is still `200`, with `status: failed` and
        its `reason`.

        Example: `curl --data-binary @query.png -H 'Content-Type: image/png'
        'http://127.0.0.1:8080/v1/maps/street/localize?fx=144&fy=144&cx=79.5&cy=44.5'`
      parameters:
        - { name: name, in: path, required: true, description: "The map: 1 to 64 of A-Z a-z 0-9 _ . - (never a path).", schema: { type: string } }
        - { name: fx, in: query, description: "Focal length along x (pixels, > 0).", schema: { type: number } }
        - { name: fy, in: query, description: "Focal length along y (pixels, > 0).", schema: { type: number } }
        - { name: cx, in: query, description: "Principal point x (pixels; top-left pixel centre 0).", schema: { type: number } }
        - { name: cy, in: query, description: "Principal point y (pixels).", schema: { type: number } }
        - { name: camera, in: query, description: "Instead of fx..cy: a COLMAP camera line, `[ID] MODEL WIDTH HEIGHT PARAMS...` (PINHOLE, SIMPLE_PINHOLE, or a model with zero distortion), its size the image's.", schema: { type: string } }
        - { name: name, in: query, description: "The query's name in the answer and the logs.", schema: { type: string } }
      requestBody:
        required: true
        content:
          image/jpeg:
            schema: { type: string, format: binary }
          image/png:
            schema: { type: string, format: binary }
          application/octet-stream:
            schema: { type: string, format: binary }
          multipart/form-data:
            schema:
              type: object
              required: [image]
              properties:
                image: { type: string, format: binary }
                intrinsics: { $ref: "#/components/schemas/Intrinsics" }
      responses:
        "200":
          description: "The answer (or `status: failed` and why)."
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Localized" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "405": { $ref: "#/components/responses/MethodNotAllowed" }
        "408":
          description: The body did not arrive within the body timeout.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Error" }
        "413":
          description: The body is over `--max-image-bytes`, or the image over `--max-image-pixels` (refused from its header, not decoded).
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Error" }
        "415":
          description: Neither an image body nor multipart.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Error" }
        "500":
          description: An internal error (a panic in the localizer, caught; the worker goes on).
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Error" }
        "503": { $ref: "#/components/responses/Unavailable" }
components:
  securitySchemes:
    bearer: { type: http, scheme: bearer }
  responses:
    BadRequest:
      description: The image or the intrinsics cannot be used; `field` says which.
      content:
        application/json:
          schema: { $ref: "#/components/schemas/Error" }
    Unauthorized:
      description: The token is missing or wrong (with `--token-file`).
      headers:
        WWW-Authenticate: { schema: { type: string } }
      content:
        application/json:
          schema: { $ref: "#/components/schemas/Error" }
    MethodNotAllowed:
      description: The path exists, not with this method.
      content:
        application/json:
          schema: { $ref: "#/components/schemas/Error" }
    NotFound:
      description: No such map (or route).
      content:
        application/json:
          schema: { $ref: "#/components/schemas/Error" }
    Unavailable:
      description: Every worker busy and the queue full, or the server stopping; retry after `Retry-After` seconds.
      headers:
        Retry-After: { schema: { type: integer } }
      content:
        application/json:
          schema: { $ref: "#/components/schemas/Error" }
  schemas:
    Error:
      type: object
      additionalProperties: false
      required: [error]
      properties:
        error:
          type: object
          additionalProperties: false
          required: [status, code, field, message]
          properties:
            status: { type: integer }
            code:
              type: string
              enum: [bad_request, unauthorized, not_found, unknown_map, method_not_allowed, timeout, body_too_large, image_too_large, unsupported_media_type, internal, unavailable]
            field: { type: [string, "null"], description: "The request field at fault: image, body, intrinsics, fx, fy, cx, cy, camera, name, query, multipart, Content-Type, Authorization." }
            message: { type: string }
    Intrinsics:
      type: object
      additionalProperties: false
      properties:
        fx: { type: number }
        fy: { type: number }
        cx: { type: number }
        cy: { type: number }
        camera: { type: string }
        name: { type: string }
    Health:
      type: object
      additionalProperties: false
      required: [status, maps, workers, busy, queued, uptime_secs]
      properties:
        status: { type: string, enum: [ok] }
        maps: { type: array, items: { type: string } }
        workers: { type: integer }
        busy: { type: integer }
        queued: { type: integer }
        uptime_secs: { type: number }
    Map:
      type: object
      additionalProperties: false
      required: [name, dataset, images, retrieval, model, refine, short_side, load_secs]
      properties:
        name: { type: string }
        dataset: { type: string }
        images: { type: integer, description: "Map (training split) images." }
        retrieval: { type: string }
        model: { type: [string, "null"] }
        refine: { type: [string, "null"], description: "The refinement's local features; null without refinement." }
        short_side: { type: integer }
        load_secs: { type: number }
    Localized:
      type: object
      additionalProperties: false
      required: [map, name, status, reason, world_from_cam, cam_from_world, centre, nn, neighbours, refinement, timing_ms]
      properties:
        map: { type: string }
        name: { type: string }
        status:
          type: string
          enum: [refined, regressed, retrieval, failed]
          description: "refined: PnP on matches; regressed: the model's relative pose on the NN's; retrieval: the NN's pose; failed: no pose."
        reason: { type: [string, "null"], description: "Why the refinement fell back, or why the query failed." }
        world_from_cam:
          type: [array, "null"]
          description: Camera to world, row-major 4x4, metres.
          items: { type: array, items: { type: number } }
        cam_from_world:
          type: [object, "null"]
          additionalProperties: false
          required: [qvec, tvec]
          properties:
            qvec: { type: array, items: { type: number } }
            tvec: { type: array, items: { type: number } }
        centre: { type: [array, "null"], items: { type: number } }
        nn: { type: [string, "null"], description: The nearest map image. }
        neighbours: { type: array, items: { type: string } }
        refinement:
          type: [object, "null"]
          additionalProperties: false
          required: [refined, matches, inliers, rmse_px]
          properties:
            refined: { type: boolean }
            matches: { type: integer }
            inliers: { type: integer }
            rmse_px: { type: [number, "null"] }
        timing_ms:
          type: object
          additionalProperties: false
          required: [decode, queue, retrieval, regression, refinement, total]
          properties:
            decode: { type: number }
            queue: { type: number }
            retrieval: { type: number }
            regression: { type: number }
            refinement: { type: number }
            total: { type: number }
