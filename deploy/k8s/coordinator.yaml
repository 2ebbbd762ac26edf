apiVersion: v1
kind: Service
metadata:
  name: granflux-coordinator
  namespace: granflux
  labels:
    app.kubernetes.io/name: granflux
    app.kubernetes.io/component: coordinator
spec:
  selector:
    app.kubernetes.io/name: granflux
    app.kubernetes.io/component: coordinator
  ports:
    - name: grpc
      port: 7070
      targetPort: grpc
      appProtocol: grpc
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: granflux-coordinator
  namespace: granflux
spec:
  serviceName: granflux-coordinator
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: granflux
      app.kubernetes.io/component: coordinator
  template:
    metadata:
      labels:
        app.kubernetes.io/name: granflux
        app.kubernetes.io/component: coordinator
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001
      containers:
        - name: coordinator
          image: granflux:latest
          args: ["coordinator", "--listen", "0.0.0.0:7070", "--data", "/var/lib/granflux", "--token-file", "/etc/granflux/token"]
          ports:
            - name: grpc
              containerPort: 7070
          env:
            - name: GRANFLUX_LOG
              value: info
          volumeMounts:
            - name: data
              mountPath: /var/lib/granflux
            - name: token
              mountPath: /etc/granflux
              readOnly: true
          readinessProbe:
            grpc:
              port: 7070
            periodSeconds: 5
          livenessProbe:
            grpc:
              port: 7070
            initialDelaySeconds: 5
            periodSeconds: 10
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
            limits:
              memory: 4Gi
      volumes:
        - name: token
          secret:
            secretName: granflux-token
            defaultMode: 0400
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 20Gi
