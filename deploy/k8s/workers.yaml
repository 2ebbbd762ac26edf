apiVersion: apps/v1
kind: Deployment
metadata:
  name: granflux-worker
  namespace: granflux
spec:
  replicas: 4
  selector:
    matchLabels:
      app.kubernetes.io/name: granflux
      app.kubernetes.io/component: worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: granflux
        app.kubernetes.io/component: worker
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
        - name: worker
          image: granflux:latest
          # One slot per requested core. With a separate worker token
          # (coordinator --worker-token-file), mount it and pass
          # --worker-token-file instead of --token-file.
          args: ["worker", "--coordinator", "http://granflux-coordinator.granflux.svc:7070", "--slots", "2", "--token-file", "/etc/granflux/token"]
          env:
            - name: GRANFLUX_LOG
              value: info
          volumeMounts:
            - name: token
              mountPath: /etc/granflux
              readOnly: true
          resources:
            requests:
              cpu: "2"
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 2Gi
      volumes:
        - name: token
          secret:
            secretName: granflux-token
            defaultMode: 0400
