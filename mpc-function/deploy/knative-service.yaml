# Knative Serving (also accepted by Cloud Run: gcloud run services replace knative-service.yaml).
# Replace the image with the one built from mpc-function/deploy/Containerfile.
apiVersion: serving.knative.dev/v1
kind: Service
metadata:
  name: mpc-function
spec:
  template:
    metadata:
      annotations:
        # Keep one instance warm: a cold start costs the controller its deadline.
        autoscaling.knative.dev/min-scale: "1"
    spec:
      # One request uses every core for its horizons; a few in parallel keep them busy.
      containerConcurrency: 8
      # Above the function's own 2.5 s limit, so clients get its JSON 503 first.
      timeoutSeconds: 5
      containers:
        - image: registry.example.invalid/mpc-function:latest
          ports:
            - containerPort: 8080
          env:
            - name: MPC_API_KEY
              valueFrom:
                secretKeyRef:
                  name: mpc-function
                  key: api-key
          resources:
            requests:
              cpu: "2"
              memory: 128Mi
            limits:
              cpu: "2"
              memory: 256Mi
          readinessProbe:
            httpGet:
              path: /health
          livenessProbe:
            httpGet:
              path: /health
